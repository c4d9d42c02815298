"""Build the environment the students' servers run in: the image's install steps, in a venv.

What students get installed has exactly one source, a folder holding the
course (``source``): today a copy of this repository, and the student edition
written by ``umirobot-edu release --out DIR`` once it exists (pass that folder
as ``source``; nothing else changes). From it:

1. the folder is copied (without ``.git``, ``.venv``, build output) into a
   scratch directory, so building never writes into the source;
2. a wheel of the package is built there (``pip wheel --no-deps``);
3. a venv (its own, under ``cache_dir``) gets ``deploy/jupyterhub/image/requirements.txt``
   and that wheel installed -- a normal install, not editable, so nothing in
   the environment leads back to the source folder;
4. ``deploy/jupyterhub/image/postBuild`` runs with the venv first on ``PATH``
   and writes the course workspace template (what each student's
   ``~/umirobot-course`` starts as) into ``<env>/share/umirobot-course``, with
   the hub's quiz files (``UMIROBOT_QUIZ_MODE=hub``: no trace of the answers;
   the hub's quiz service checks them), which is then checked file by file.

The Dockerfile of the Kubernetes image runs the same three files
(``requirements.txt``, the wheel, ``postBuild``), so this is also the test of
the image's install steps on a machine without Docker.
"""
from __future__ import annotations

import fcntl
import hashlib
import json
import os
import shutil
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

from umirobot_edu.course.quiz.student import QUIZ_MODES, STUDENT_SUFFIX, load_student_quiz

#: the extras a student's server needs besides the core: JupyterLab, and cvxpy for lecture 12 (the Dockerfile
#: installs the same: ``/tmp/course[lab,cvxpy]``)
STUDENT_EXTRAS = "lab,cvxpy"
#: where the image's install files live inside a source folder
IMAGE_DIR = Path("deploy") / "jupyterhub" / "image"
#: what a source copy leaves out: version control, local environments, build output
IGNORED = (".git", ".venv", "venv", "build", "dist", "node_modules", "__pycache__",
           ".ipynb_checkpoints", ".pytest_cache", "*.egg-info", "*.pyc")
#: the workspace template, relative to the environment's prefix
TEMPLATE = Path("share") / "umirobot-course"
MARKER = ".umirobot-hub-env.json"


class BuildError(RuntimeError):
    """Building the students' environment failed; ``str()`` says which step and why."""


@dataclass(frozen=True)
class StudentEnvironment:
    """A built environment: ``prefix`` (the venv), its ``python``, ``bin`` and workspace ``template``."""

    prefix: Path
    source_key: str

    @property
    def bin(self) -> Path:
        return self.prefix / "bin"

    @property
    def python(self) -> Path:
        return self.bin / "python"

    @property
    def template(self) -> Path:
        return self.prefix / TEMPLATE

    def base_prefix(self) -> Path:
        """The interpreter installation the venv was made from (``home`` in ``pyvenv.cfg``)."""
        for line in (self.prefix / "pyvenv.cfg").read_text().splitlines():
            key, _, value = line.partition("=")
            if key.strip() == "home":
                return Path(value.strip()).parent
        raise BuildError(f"{self.prefix}/pyvenv.cfg has no 'home' line; rebuild the environment")


def default_cache_dir() -> Path:
    """``$XDG_CACHE_HOME/umirobot-edu/hub`` (default ``~/.cache/umirobot-edu/hub``)."""
    base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    return base / "umirobot-edu" / "hub"


def _tree_key(root: Path) -> str:
    """A hash of every file's path and content under ``root`` (what decides a rebuild)."""
    digest = hashlib.sha256()
    for path in sorted(p for p in root.rglob("*") if p.is_file()):
        digest.update(path.relative_to(root).as_posix().encode() + b"\0")
        digest.update(hashlib.sha256(path.read_bytes()).digest())
    return digest.hexdigest()[:16]


def _run(step: str, cmd: list[str], **kwargs) -> None:
    result = subprocess.run(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, **kwargs)
    if result.returncode != 0:
        raise BuildError(f"{step} failed (exit {result.returncode}): {' '.join(map(str, cmd))}\n"
                                f"{result.stdout[-3000:]}")


def copy_source(source: Path, dest: Path) -> Path:
    """Copy the course folder ``source`` to ``dest`` without version control or local environments."""
    source = Path(source).resolve()
    if not (source / "pyproject.toml").is_file() or not (source / "umirobot_edu").is_dir():
        raise BuildError(f"{source} is not a course folder: expected pyproject.toml and umirobot_edu/ "
                                "(the student edition from 'umirobot-edu release --out DIR', or this repository)")
    if not (source / IMAGE_DIR / "requirements.txt").is_file():
        raise BuildError(f"{source} has no {IMAGE_DIR}/requirements.txt; the edition must carry "
                                "deploy/jupyterhub/ (the image's install steps)")
    shutil.copytree(source, dest, ignore=shutil.ignore_patterns(*IGNORED), symlinks=True)
    return dest


def _build_requires(src: Path) -> list[str]:
    """The package's ``[build-system] requires`` (setuptools, by default)."""
    try:
        import tomllib
    except ImportError:  # Python 3.10
        return ["setuptools>=77", "wheel"]
    return list(tomllib.loads((src / "pyproject.toml").read_text()).get("build-system", {})
                .get("requires", ["setuptools>=77"]))


def _dependency_key(src: Path) -> str:
    """What forces a fresh venv: the requirements, the package's dependencies, the interpreter."""
    digest = hashlib.sha256(sys.version.encode())
    digest.update((src / IMAGE_DIR / "requirements.txt").read_bytes())
    text = (src / "pyproject.toml").read_text()
    try:
        import tomllib  # Python >= 3.11; on 3.10 the whole file decides

        project = tomllib.loads(text).get("project", {})
        extras = project.get("optional-dependencies", {})
        text = json.dumps([project.get("dependencies", []), project.get("requires-python", ""),
                           [extras.get(name, []) for name in STUDENT_EXTRAS.split(",")]])
    except ImportError:
        pass
    digest.update(text.encode())
    return digest.hexdigest()[:16]


def check_template_quizzes(template: Path, quiz_mode: str) -> None:
    """Raise :class:`BuildError` unless every quiz file of the workspace ``template`` is of ``quiz_mode``.

    A hub runs the quiz service, and its students must get the hub files: a
    local file there (an older ``postBuild``, a stray ``UMIROBOT_QUIZ_MODE``)
    would give every answer away, and a hub file without the service could not
    be answered at all.
    """
    found: dict[str, list[str]] = {mode: [] for mode in QUIZ_MODES}
    for path in sorted((Path(template) / "quizzes").glob(f"*{STUDENT_SUFFIX}")):
        try:
            found[load_student_quiz(path).get("mode", "local")].append(path.name)
        except ValueError as exc:
            raise BuildError(f"postBuild wrote a quiz file the widget cannot read: {exc}") from None
    if quiz_mode == "hub" and found["local"]:
        what = "is a local quiz file" if len(found["local"]) == 1 else "are local quiz files"
        raise BuildError(f"{template}: {', '.join(found['local'])} {what}: anyone can recover the answers from "
                         "them, and a hub's students get the hub files (postBuild with UMIROBOT_QUIZ_MODE=hub)")
    if quiz_mode == "local" and found["hub"]:
        raise BuildError(f"{template} holds hub quiz files ({', '.join(found['hub'])}), which only a hub's quiz "
                         "service can check; a course served without it needs UMIROBOT_QUIZ_MODE=local")


def build_environment(source: Path, cache_dir: Path | None = None, log=print,
                      quiz_mode: str = "hub") -> StudentEnvironment:
    """Build (or reuse) the students' environment from the course folder ``source``.

    Parameters
    ----------
    source
        The course folder students receive (the student edition, or this repository).
    cache_dir
        Where environments are kept (default :func:`default_cache_dir`); one venv
        per set of dependencies, reinstalled with the new wheel when only the
        course changed. A lock keeps two builders apart.
    log
        Called with one line per step.
    quiz_mode
        The quiz files the workspace template gets (``postBuild``'s
        ``UMIROBOT_QUIZ_MODE``): ``"hub"`` (the default: the hub's quiz service
        checks the answers) or ``"local"`` (formative, for a hub without it).
        Set here whatever the caller's environment says, and checked after the build.

    Returns
    -------
    StudentEnvironment
    """
    if quiz_mode not in QUIZ_MODES:  # before anything is built
        raise BuildError(f"quiz_mode must be {' or '.join(map(repr, QUIZ_MODES))}, not {quiz_mode!r}")
    cache_dir = Path(cache_dir or default_cache_dir())
    cache_dir.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="umirobot-hub-build-") as scratch, \
            open(cache_dir / ".lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        src = copy_source(Path(source), Path(scratch) / "src")
        source_key = _tree_key(src)
        prefix = cache_dir / f"env-{_dependency_key(src)}"
        env = StudentEnvironment(prefix, source_key)
        marker = prefix / MARKER
        state = json.loads(marker.read_text()) if marker.is_file() else {}
        if state.get("source") == source_key and state.get("quiz_mode") == quiz_mode:
            log(f"hub: students' environment up to date: {prefix}")
            return env
        fresh = not state.get("dependencies")  # also after a build that stopped half-way
        pip = [str(prefix / "bin" / "python"), "-m", "pip", "install", "--quiet", "--disable-pip-version-check"]
        if fresh:
            log(f"hub: creating the students' environment {prefix} (first time: a few minutes) ...")
            shutil.rmtree(prefix, ignore_errors=True)
            _run("creating the venv", [sys.executable, "-m", "venv", str(prefix)])
        _run("installing the build requirements", pip + _build_requires(src))
        log(f"hub: building the package from {Path(source).resolve()} ...")
        wheels = Path(scratch) / "wheels"
        # built by the environment itself (its build requirements are installed): no download per build
        _run("building the wheel", [str(prefix / "bin" / "python"), "-m", "pip", "wheel", "--quiet", "--no-deps",
                                    "--no-build-isolation", "--wheel-dir", str(wheels), str(src)])
        wheel = next(wheels.glob("*.whl"))
        if fresh:
            # a normal install (never -e): the environment holds a copy, not a path to the source
            _run("installing the requirements and the package",
                 pip + ["-r", str(src / IMAGE_DIR / "requirements.txt"), f"{wheel}[{STUDENT_EXTRAS}]"])
            marker.write_text(json.dumps({"dependencies": True}))
        else:  # same dependencies (else the key, and so the folder, would differ): the course only
            _run("reinstalling the package", pip + ["--force-reinstall", "--no-deps", str(wheel)])
        shutil.rmtree(env.template, ignore_errors=True)
        env.template.parent.mkdir(parents=True, exist_ok=True)
        post_env = dict(os.environ, PATH=f"{env.bin}{os.pathsep}{os.environ.get('PATH', '')}",
                        VIRTUAL_ENV=str(prefix), UMIROBOT_COURSE_TEMPLATE=str(env.template),
                        UMIROBOT_QUIZ_MODE=quiz_mode)
        post_env.pop("PYTHONPATH", None)
        _run("postBuild", ["bash", str(src / IMAGE_DIR / "postBuild")], cwd=src, env=post_env)
        if not (env.template / "index.ipynb").is_file():
            raise BuildError(f"postBuild wrote no course index into {env.template}")
        check_template_quizzes(env.template, quiz_mode)
        marker.write_text(json.dumps({"dependencies": True, "source": source_key, "wheel": wheel.name,
                                      "quiz_mode": quiz_mode}))
        log(f"hub: students' environment ready: {prefix}")
        return env

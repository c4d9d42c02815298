"""The edition's own git repository: recognise a previous edition, commit a staging tree on top of it.

The edition's history is its own: a release's files are written into a clean
staging folder, added to the *edition's* object store through a temporary
index (``git add`` with the staging folder as work tree), turned into a tree
(``git write-tree``) and a commit whose only parent is the edition's previous
commit (``git commit-tree -p``). Nothing is ever fetched, filtered or grafted
from the instructor's repository, so no object of it can reach the edition.
"""
from __future__ import annotations

import json
import os
import subprocess
import tempfile
from dataclasses import dataclass
from pathlib import Path

from umirobot_edu.instructor.release.content import EDITION_FORMAT, MARKER

BRANCH = "main"
#: who commits when the edition repository has no identity configured
FALLBACK_NAME, FALLBACK_EMAIL = "umirobot-edu release", "release@umirobot-edu.invalid"


class NotAnEdition(RuntimeError):
    """``--out`` names a folder that is not a previous edition (``str()`` says what it is instead)."""


class GitError(RuntimeError):
    """A git command failed; ``str()`` holds the command and git's message."""


@dataclass(frozen=True)
class Previous:
    """The edition's last commit (``None`` for a new edition) and its marker."""

    commit: str | None
    marker: dict


def git(repo: Path, *args: str, env: dict | None = None, input_: str | None = None) -> str:
    """Run ``git -C repo ARGS`` and return its stdout (stripped); raise :class:`GitError` on failure."""
    result = subprocess.run(["git", "-C", str(repo), *args], capture_output=True, text=True, input=input_,
                            env={**os.environ, **(env or {})})
    if result.returncode:
        raise GitError(f"git {' '.join(args)} failed in {repo}: {result.stderr.strip() or result.stdout.strip()}")
    return result.stdout.strip()


def _is_own_repository(out: Path) -> bool:
    """True when ``out`` is the top of its own git repository (not a folder inside another one)."""
    if not (out / ".git").exists():
        return False
    try:
        top = git(out, "rev-parse", "--show-toplevel")
    except GitError:
        return False
    return Path(top).resolve() == out.resolve()


def open_edition(out: Path) -> Previous:
    """Check that ``out`` may receive a release: a missing or empty folder, or a previous edition.

    Raises :class:`NotAnEdition` naming the problem otherwise: files but no
    repository, a repository whose last commit has no edition marker, a
    detached HEAD, or changes not committed by a release (they would be lost).
    """
    out = Path(out)
    if not out.exists() or (out.is_dir() and not any(out.iterdir())):
        return Previous(None, {})
    if not out.is_dir():
        raise NotAnEdition(f"{out} is a file, not a folder; --out names the edition's folder")
    if not _is_own_repository(out):
        raise NotAnEdition(f"{out} is not empty and is not a student edition (it is not a git repository "
                           "of its own); give an empty or new folder, or the folder of a previous release")
    try:
        head = git(out, "rev-parse", "--verify", "-q", "HEAD^{commit}")
    except GitError:
        raise NotAnEdition(f"{out} is a git repository without any commit, not a student edition; "
                           "give an empty or new folder, or the folder of a previous release") from None
    try:
        marker = json.loads(git(out, "show", f"HEAD:{MARKER}"))
    except (GitError, ValueError):
        marker = None
    if (not isinstance(marker, dict) or marker.get("format") != EDITION_FORMAT
            or not isinstance(marker.get("release"), int) or marker["release"] < 1):
        raise NotAnEdition(f"{out} is a git repository but not a student edition: its last commit has no "
                           f"{MARKER} written by 'umirobot-edu release'; refusing to add to it")
    try:
        git(out, "symbolic-ref", "-q", "HEAD")
    except GitError:
        raise NotAnEdition(f"{out}: HEAD is detached; check out the edition's branch ({BRANCH}) first") from None
    changed = git(out, "status", "--porcelain", "--untracked-files=no")
    if changed:
        raise NotAnEdition(f"{out} has changes no release made (they would be lost):\n{changed}\n"
                           "commit or discard them in the edition first")
    return Previous(head, marker)


def _identity(out: Path) -> dict:
    """Author/committer environment: the edition's git identity if it has one, else the fallback."""
    env = {}
    for key, var, fallback in (("user.name", "NAME", FALLBACK_NAME), ("user.email", "EMAIL", FALLBACK_EMAIL)):
        try:
            git(out, "config", key)
        except GitError:
            env[f"GIT_AUTHOR_{var}"] = env[f"GIT_COMMITTER_{var}"] = fallback
    return env


def commit_staging(out: Path, staging: Path, previous: Previous, message: str) -> str:
    """Commit the staging folder as the edition's next commit; update its branch and files; return the id."""
    out = Path(out)
    if previous.commit is None:
        out.mkdir(parents=True, exist_ok=True)
        git(out, "init", "-q", "-b", BRANCH)
    with tempfile.TemporaryDirectory(prefix="umirobot-edition-index-") as scratch:
        env = {"GIT_INDEX_FILE": str(Path(scratch) / "index")}
        # -f: the staging folder holds exactly the release; the edition's .gitignore must drop nothing
        git(staging, f"--git-dir={out.absolute() / '.git'}", f"--work-tree={staging}", "add", "-A", "-f", ".",
            env=env)
        tree = git(out, "write-tree", env=env)
    parents = ["-p", previous.commit] if previous.commit else []
    commit = git(out, "commit-tree", tree, *parents, "-F", "-", env=_identity(out), input_=message)
    # compare-and-swap: fails if the branch moved while we built (all zeros: it must not exist yet)
    git(out, "update-ref", git(out, "symbolic-ref", "HEAD"), commit, previous.commit or "0" * 40)
    git(out, "reset", "-q", "--hard", commit)  # the folder's files become the release's
    return commit

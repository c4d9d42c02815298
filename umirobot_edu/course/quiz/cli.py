"""``umirobot-edu quiz install-key TOKEN``: the quiz command as students have it.

A student installs the key their instructor sent them once; from then on the
quiz widget signs every attempt (:mod:`umirobot_edu.course.quiz.keys`). Where
the instructor's tools are installed, ``umirobot-edu quiz`` is their command
(:mod:`umirobot_edu.instructor.quiz.cli`), which has this action too.
"""
from __future__ import annotations

import argparse
import sys

from umirobot_edu.course.quiz.keys import KeyFileError, install_key

__all__ = ["add_install_key", "install", "cli"]


def add_install_key(sub: argparse._SubParsersAction) -> None:
    """Add the ``install-key`` action to a ``quiz`` parser's sub-commands."""
    p = sub.add_parser("install-key", help="students: install the key your instructor sent you")
    p.add_argument("token", help="the whole key line, uqk1....")
    p.add_argument("--dir", default=None, help="key folder (default ~/.config/umirobot-edu/quiz-keys)")


def install(args: argparse.Namespace) -> int:
    """Install the key of ``args.token`` (in ``args.dir``, or the default key folder)."""
    path = install_key(args.token, args.dir)
    print(f"key installed: {path}. Your quiz answers are now signed.")
    return 0


def cli(command: str, argv: list[str]) -> int:
    """Run ``umirobot-edu quiz install-key TOKEN``; returns the exit status."""
    top = argparse.ArgumentParser(prog=f"umirobot-edu {command}", description="The weekly quizzes: install your key.")
    add_install_key(top.add_subparsers(dest="action", required=True))
    args = top.parse_args(argv)
    try:
        return install(args)
    except (KeyFileError, OSError) as exc:
        print(f"umirobot-edu {command} {args.action}: {exc}", file=sys.stderr)
        return 1

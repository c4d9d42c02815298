"""``umirobot-edu`` / ``python -m umirobot_edu``: a thin dispatcher.

Each command lives in the module that does the work; that module's
``cli(command, argv)`` parses its own arguments. Modules are imported only
when their command runs, so ``umirobot-edu quiz check`` does not pay for
cvxpy or meshcat.

The students' commands are :data:`COMMANDS`; the instructor's
(``umirobot_edu.instructor.COMMANDS``) are added where that package is
installed, so the student edition's ``umirobot-edu --help`` lists only what
a student can run.
"""
from __future__ import annotations

import importlib
import importlib.util
import sys

#: the students' commands: command -> (module, one-line help)
COMMANDS: dict[str, tuple[str, str]] = {
    "lab": ("umirobot_edu.course.launcher", "open JupyterLab on your course workspace (the default)"),
    "doctor": ("umirobot_edu.course.doctor", "check your set-up and say what to fix"),
    "firmware": ("umirobot_edu.arms.firmware.build", "build the UNO firmware, or flash it to a kit"),
    "board": ("umirobot_edu.arms.firmware.emulator", "run the emulated UNO (--emulate) on a pty"),
    "share": ("umirobot_edu.arms.remote.cli", "serve an arm to one remote client over RFC 2217"),
    "quiz": ("umirobot_edu.course.quiz.cli", "install the quiz key your instructor sent you (install-key)"),
    "challenge": ("umirobot_edu.course.challenge", "the challenge: score the other teams, your statement, the hand-in"),
    "survey": ("umirobot_edu.course.survey", "answer the end-of-course survey (on the hub, anonymous)"),
    "handin": ("umirobot_edu.course.handin", "bundle your quiz answers and assignment notebooks into a zip for the LMS"),
    "book": ("umirobot_edu.course.book", "build the lectures as a website, every lecture run (needs the [book] extra)"),
}
#: the instructor's tools, a package the student edition does not ship; named, never imported, here
INSTRUCTOR = "umirobot_edu.instructor"


def commands() -> dict[str, tuple[str, str]]:
    """The commands of this installation: the students', plus the instructor's where those are installed.

    An instructor command of the same name as a student one (``quiz``) replaces it:
    the instructor's ``quiz`` has every action, ``install-key`` included.
    """
    table = dict(COMMANDS)
    if importlib.util.find_spec(INSTRUCTOR) is not None:
        table.update(importlib.import_module(INSTRUCTOR).COMMANDS)
    return table


def _usage(table: dict[str, tuple[str, str]]) -> str:
    lines = ["usage: umirobot-edu COMMAND [options]", "", "commands:"]
    lines += [f"  {name:<10} {help_}" for name, (_, help_) in table.items()]
    lines += ["", "Run 'umirobot-edu COMMAND --help' for a command's options."]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    table = commands()
    if args and args[0] in ("-h", "--help"):
        print(_usage(table))
        return 0
    command = args.pop(0) if args and not args[0].startswith("-") else "lab"
    if command not in table:
        print(f"umirobot-edu: unknown command {command!r}\n\n{_usage(table)}", file=sys.stderr)
        return 2
    module = importlib.import_module(table[command][0])
    result = module.cli(command, args)
    return int(result or 0)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())

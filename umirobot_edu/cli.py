"""``umirobot-edu`` / ``python -m umirobot_edu``: a thin dispatcher.

Each command lives in the module that does the work; that module's
``cli(command, argv)`` parses its own arguments. Modules are imported only
when their command runs, so ``umirobot-edu quiz check`` does not pay for
cvxpy or meshcat.
"""
from __future__ import annotations

import importlib
import sys

#: command -> (module, one-line help)
COMMANDS: dict[str, tuple[str, str]] = {
    "lab": ("umirobot_edu.course.launcher", "open JupyterLab on your course workspace (the default)"),
    "doctor": ("umirobot_edu.course.launcher", "check your set-up and say what to fix"),
    "firmware": ("umirobot_edu.arms.firmware", "build the UNO firmware, or flash it to a kit"),
    "board": ("umirobot_edu.arms.emulator", "run the emulated UNO (--emulate) on a pty"),
    "share": ("umirobot_edu.arms.remote", "serve an arm to one remote client over RFC 2217"),
    "assign": ("umirobot_edu.course.grading.commands", "write the student version of an assignment"),
    "grade": ("umirobot_edu.course.grading.commands", "grade submissions of an assignment"),
    "gradebook": ("umirobot_edu.course.grading.gradebook", "rebuild a batch's gradebook and exports from its results"),
    "release": ("umirobot_edu.course.release", "write the student edition (the repository students clone)"),
    "quiz": ("umirobot_edu.course.quiz.cli", "check, grade or export the weekly quizzes"),
    "hub": ("umirobot_edu.course.hub.cli", "run the course's JupyterHub on this machine (--demo)"),
    "collect": ("umirobot_edu.course.hub.collect", "collect an assignment's submissions from the hub (--hub URL)"),
}


def _usage() -> str:
    lines = ["usage: umirobot-edu COMMAND [options]", "", "commands:"]
    lines += [f"  {name:<10} {help_}" for name, (_, help_) in COMMANDS.items()]
    lines += ["", "Run 'umirobot-edu COMMAND --help' for a command's options."]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    if args and args[0] in ("-h", "--help"):
        print(_usage())
        return 0
    command = args.pop(0) if args and not args[0].startswith("-") else "lab"
    if command not in COMMANDS:
        print(f"umirobot-edu: unknown command {command!r}\n\n{_usage()}", file=sys.stderr)
        return 2
    module = importlib.import_module(COMMANDS[command][0])
    result = module.cli(command, args)
    return int(result or 0)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())

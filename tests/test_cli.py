"""The CLI dispatcher: every command answers --help; unknown commands are refused.

These tests ship in the student edition too: there ``cli.commands()`` is the
students' table alone (``tests/test_release.py`` checks the edition's ``--help``).
"""
import importlib.util
import subprocess
import sys

import pytest

from umirobot_edu import cli


@pytest.mark.parametrize("command", sorted(cli.commands()))
def test_every_command_has_help(command):
    out = subprocess.run([sys.executable, "-m", "umirobot_edu", command, "--help"],
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert f"umirobot-edu {command}" in out.stdout


def test_usage_and_unknown_command(capsys):
    assert cli.main(["--help"]) == 0
    assert "commands:" in capsys.readouterr().out
    assert cli.main(["no-such-command"]) == 2
    assert "unknown command" in capsys.readouterr().err


def test_students_commands_are_in_every_table():
    assert set(cli.COMMANDS) <= set(cli.commands())
    assert {"lab", "doctor", "firmware", "board", "share", "quiz", "handin", "challenge", "survey", "book"} == set(cli.COMMANDS)


def test_the_instructors_commands_come_from_the_instructor_package():
    if importlib.util.find_spec(cli.INSTRUCTOR) is None:
        pytest.skip("the student edition: no instructor commands (tests/test_release.py checks its --help)")
    table = cli.commands()
    assert {"assign", "grade", "gradebook", "release", "hub", "collect"} <= set(table)
    assert table["quiz"][0] == "umirobot_edu.instructor.quiz.cli"  # the superset replaces the students' quiz
    for name in ("challenge", "survey"):  # the same: results and reports beside the students' actions
        assert table[name][0] == "umirobot_edu.instructor.challenge.cli"


def test_quiz_does_not_import_heavy_libraries():
    code = ("import sys\nfrom umirobot_edu import cli\ncli.main(['quiz', 'install-key', 'not-a-token'])\n"
            "print('cvxpy' in sys.modules, 'meshcat' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.stdout.strip().splitlines()[-1] == "False False", out.stdout + out.stderr

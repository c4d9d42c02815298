"""The CLI dispatcher: every command answers --help; unknown commands are refused."""
import subprocess
import sys

import pytest

from umirobot_edu import cli


@pytest.mark.parametrize("command", sorted(cli.COMMANDS))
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


def test_quiz_check_does_not_import_heavy_libraries():
    code = ("import sys\nfrom umirobot_edu import cli\ncli.main(['quiz', 'check'])\n"
            "print('cvxpy' in sys.modules, 'meshcat' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.stdout.strip().splitlines()[-1] == "False False", out.stdout + out.stderr

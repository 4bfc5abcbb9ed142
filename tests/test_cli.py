import subprocess
import sys

import pytest

from vitacbullet.cli import COMMANDS, main


def run_cli(*args):
    return subprocess.run([sys.executable, "-m", "vitacbullet.cli", *args], capture_output=True, text=True)


def test_unknown_command_names_the_choices():
    r = run_cli("frobnicate")
    assert r.returncode == 2
    assert "unknown command 'frobnicate'" in r.stderr and "demos" in r.stderr
    assert "Traceback" not in r.stderr


def test_help_lists_commands():
    r = run_cli("--help")
    assert r.returncode == 0


def test_every_command_prints_help(capsys):
    """The argument types are built when a parser is (a broken one breaks its command's --help)."""
    for name in COMMANDS:
        with pytest.raises(SystemExit) as e:
            main([name, "--help"])
        assert e.value.code == 0 and f"usage: vitacbullet {name}" in capsys.readouterr().out, name

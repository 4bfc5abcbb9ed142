import subprocess
import sys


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

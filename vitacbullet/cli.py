"""The ``vitacbullet`` command line.

Each sub-command lives in its own module ``vitacbullet.commands.<name>`` that defines
``HELP`` (one line), ``add_arguments(parser)`` and ``run(args) -> int``. A command line imports only
its own command's module (``vitacbullet --help`` imports them all to list them), so one broken command
cannot break the others.

Bad input ends in one line on stderr, ``vitacbullet <command>: error: ...``, and exit status 2: a
VitacError from the command, or a usage error from parsing (the argument types in
``vitacbullet.commands`` check counts, sizes and paths there, before any work starts).
"""
from __future__ import annotations

import argparse
import importlib
import sys

from vitacbullet.errors import VitacError

# command name -> module under vitacbullet.commands
COMMANDS = {
    "quickstart": "quickstart",
    "demos": "demos",
    "export": "export",
    "view": "view",
    "train": "train",
    "eval": "evaluate",
    "executor-check": "executor_check",
    "benchmark": "benchmark",
    "compare": "compare",
    "bench": "bench",
    "tmc-video": "tmc_video",
    "tmc-analysis": "tmc_analysis",
    "snapshot": "snapshot",
}


def _load(name: str):
    try:
        return importlib.import_module(f"vitacbullet.commands.{COMMANDS[name]}")
    except ModuleNotFoundError as e:
        if e.name == f"vitacbullet.commands.{COMMANDS[name]}":
            return None  # not built yet
        raise


class _UsageError(Exception):
    pass


class _Parser(argparse.ArgumentParser):
    """argparse, with a usage error raised for ``main`` to print as one line (not usage text + error)."""

    def error(self, message):
        raise _UsageError(message)


def _prog(command: str | None) -> str:
    return "vitacbullet" if command is None else f"vitacbullet {command}"


def _refuse(command: str | None, message) -> int:
    prog = _prog(command)
    print(f"{prog}: error: " + " ".join(str(message).splitlines()), file=sys.stderr)  # one line, always
    return 2


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    parser = _Parser(prog="vitacbullet", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMANDS:
        if only is not None and name != only:
            # --help lists every command; only the chosen one imports its module
            sub.add_parser(name)
            continue
        mod = _load(name)
        if mod is None:
            continue
        p = sub.add_parser(name, help=mod.HELP, description=mod.HELP)
        mod.add_arguments(p)
        p.set_defaults(_run=mod.run)
    return parser


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    chosen = next((a for a in argv if not a.startswith("-")), None)
    if chosen is not None and chosen not in COMMANDS:
        return _refuse(None, f"unknown command {chosen!r}; choose one of: {', '.join(COMMANDS)}")
    parser = build_parser(only=chosen)
    try:
        args = parser.parse_args(argv)
        args._argv = argv  # the command line as typed (train --nproc re-runs it under torchrun)
    except _UsageError as e:
        return _refuse(chosen, f"{e}; see `{_prog(chosen)} --help`")
    if not hasattr(args, "_run"):
        if chosen is not None:
            return _refuse(None, f"command {chosen!r} is not available in this version")
        parser.print_help()
        return 0
    try:
        return int(args._run(args) or 0)
    except VitacError as e:
        return _refuse(chosen, e)
    except KeyboardInterrupt:
        print(f"vitacbullet {chosen}: interrupted; finished work is kept, rerun with --resume where supported",
              file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())

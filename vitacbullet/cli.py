"""The ``vitacbullet`` command line.

Each sub-command lives in its own module ``vitacbullet.commands.<name>`` that defines
``HELP`` (one line), ``add_arguments(parser)`` and ``run(args) -> int``. Modules are imported only
when their command runs, so ``vitacbullet --help`` stays fast and one broken command cannot
break the others.
"""
from __future__ import annotations

import argparse
import importlib
import sys

# command name -> module under vitacbullet.commands
COMMANDS = {
    "quickstart": "quickstart",
    "demos": "demos",
    "view": "view",
    "train": "train",
    "eval": "evaluate",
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


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="vitacbullet", description=__doc__.splitlines()[0])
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
    from vitacbullet.errors import VitacError

    argv = list(sys.argv[1:] if argv is None else argv)
    chosen = next((a for a in argv if not a.startswith("-")), None)
    if chosen is not None and chosen not in COMMANDS:
        print(f"vitacbullet: error: unknown command {chosen!r}; choose one of: {', '.join(COMMANDS)}",
              file=sys.stderr)
        return 2
    parser = build_parser(only=chosen)
    args = parser.parse_args(argv)
    if not hasattr(args, "_run"):
        if chosen is not None:
            print(f"vitacbullet: error: command {chosen!r} is not available in this version", file=sys.stderr)
            return 2
        parser.print_help()
        return 0
    try:
        return int(args._run(args) or 0)
    except VitacError as e:
        print(f"vitacbullet {chosen}: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"vitacbullet {chosen}: interrupted; finished work is kept, rerun with --resume where supported",
              file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())

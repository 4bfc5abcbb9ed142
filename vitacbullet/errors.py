"""User-facing errors.

Anything a user can get wrong (a name, a path, a shape, a file) raises ``VitacError`` with a
message that names the problem and the fix. The CLI prints it as one line, without a traceback.
"""
from __future__ import annotations

import sys
from typing import Iterable


class VitacError(Exception):
    """An error caused by user input; its message says what is wrong and how to fix it."""


def check_choice(what: str, value, allowed: Iterable) -> None:
    """Raise a VitacError naming the allowed values when ``value`` is not one of them."""
    allowed = list(allowed)
    if value not in allowed:
        raise VitacError(f"unknown {what} {value!r}; choose one of: {', '.join(map(str, allowed))}")


def run_script(fn, prog: str) -> int:
    """Run a module's ``main`` body: a VitacError becomes one line on stderr and exit status 2."""
    try:
        return int(fn() or 0)
    except VitacError as e:
        print(f"{prog}: error: {e}", file=sys.stderr)
        return 2

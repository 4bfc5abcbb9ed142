"""The sub-commands of ``vitacbullet`` (one module each, see ``vitacbullet.cli``) and the argument types
they share.

Every number, size and path a user types is checked by its argparse ``type=`` while the command line
is parsed, so bad input is refused in one line before any work starts and nothing is written: a
count of 0 never falls back to a default, and an ``--out`` that cannot be written is refused before a
recording or a training fills it. Names (task, policy, preset ...) are checked by ``check_names`` at
the top of ``run``, against the registries that define them.
"""
from __future__ import annotations

import argparse
import math

from vitacbullet.errors import VitacError, check_choice
from vitacbullet.io import check_input, check_output_dir, check_output_file
from vitacbullet.schema import LIGHTING_MODES, VARIATIONS
from vitacbullet.tasks import task_class, task_names


def _number(kind, lowest: float, strict: bool, what: str):
    def parse(text):
        try:
            value = kind(text)
        except ValueError:
            value = None
        if value is None or not math.isfinite(value) or value < lowest or (strict and value == lowest):
            raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}")
        return value
    parse.__name__ = what  # argparse names the type in some of its own messages
    return parse


positive_int = _number(int, 0, True, "a whole number >= 1")
nonneg_int = _number(int, 0, False, "a whole number >= 0")
positive_float = _number(float, 0.0, True, "a number > 0")
finite_float = _number(float, -math.inf, False, "a finite number")


def _path_type(check, *args, **kwargs):
    def parse(text):
        try:
            return check(text, *args, **kwargs)
        except VitacError as e:
            raise argparse.ArgumentTypeError(str(e)) from None
    return parse


def output_dir(what: str, flag: str = "--out"):
    """An argparse type: a folder ``what`` writes into (not a file, and makeable)."""
    return _path_type(check_output_dir, what, flag=flag)


def output_file(what: str, suffix: str | None = None, flag: str = "--out"):
    """An argparse type: a file ``what`` writes (not a folder, with ``suffix``, in a makeable folder)."""
    return _path_type(check_output_file, what, suffix, flag=flag)


def input_path(what: str, kind: str | None = None):
    """An argparse type: an existing file or folder (``kind`` "file" or "folder" when only one will do)."""
    return _path_type(check_input, what, kind)


def check_names(args) -> None:
    """Refuse an unknown task, lighting mode or variation in ``args`` (those it has) before any work."""
    # cut on purpose: the task registry loads numpy, cv2 and pybullet, which the commands that name no
    # task (compare, tmc-video, bench ...) should not pay for
    for attr in ("task", "scene"):  # snapshot's --scene is a task too, or 'none'
        name = getattr(args, attr, None)
        if name is not None and (attr, name) != ("scene", "none"):
            task_class(name)
    for attr, what, allowed in (("lighting", "lighting mode", LIGHTING_MODES), ("variation", "variation", VARIATIONS)):
        if getattr(args, attr, None) is not None:
            check_choice(what, getattr(args, attr), allowed)


def expert_options_help() -> str:
    """The tasks' expert options for ``--expert-option``'s help, from the registry: "task: a, b; …"."""
    return "; ".join(f"{t}: {', '.join(task_class(t).expert_options)}" for t in task_names()
                     if task_class(t).expert_options)


def name_values(items, flag: str, example: str) -> dict:
    """``NAME=VALUE`` strings (``--expert-option``, ``--scene-option``) to {name: number}, before anything
    is written; ``example`` goes into the error."""
    opts = {}
    for item in items:
        name, sep, value = item.partition("=")
        try:
            opts[name.strip()] = float(value)
        except ValueError:
            sep = ""
        if not sep or not name.strip():
            raise VitacError(f"{flag} {item!r}: write NAME=VALUE with a number, e.g. {example}")
    return opts

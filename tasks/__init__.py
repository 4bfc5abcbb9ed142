"""Task registry: short CLI names -> task classes (one module per task)."""
from __future__ import annotations

import importlib
from collections import Counter

from vitacbullet.errors import VitacError, check_choice
from vitacbullet.schema import TASKS

# short name -> "module:Class" under vitacbullet.tasks
TASK_CLASSES = {
    "whiteboard_erasing": "whiteboard_erasing:WhiteboardErasing",
    "tube_collection": "tube_collection:TubeCollection",
    "lightbulb_insertion": "lightbulb_insertion:LightbulbInsertion",
    "pencil_sharpening": "pencil_sharpening:PencilSharpening",
}


def available_tasks() -> list:
    """Tasks whose module exists in this version."""
    out = []
    for name, target in TASK_CLASSES.items():
        try:
            importlib.import_module(f"vitacbullet.tasks.{target.split(':')[0]}")
            out.append(name)
        except ModuleNotFoundError:
            pass
    return out


def task_class(name: str):
    check_choice("task", name, list(TASKS))
    mod, cls = TASK_CLASSES[name].split(":")
    try:  # import only this task's module: another task's problem must not break this one
        module = importlib.import_module(f"vitacbullet.tasks.{mod}")
    except ModuleNotFoundError as e:
        if e.name != f"vitacbullet.tasks.{mod}":
            raise
        raise VitacError(f"task {name!r} is not available in this version; available: "
                         f"{', '.join(available_tasks())}") from None
    return getattr(module, cls)


def check_task_revision(task, revision, what: str, fix: str) -> None:
    """Refuse ``what`` (demos, a checkpoint) made with another revision of ``task``'s scene: a policy
    trained on one version is not a result on the other (``Task.revision``). Datasets of other tasks (a
    user's own recordings, the tests' synthetic ones) have no revision to check."""
    if task not in TASKS:
        return
    now = task_class(task).revision
    if int(revision) != now:
        raise VitacError(f"{what} was made with revision {revision} of task {task!r}, but this version's "
                         f"{task!r} is revision {now} (README: the task changed); {fix}")


def make_task(name: str):
    return task_class(name)()


def failure_names(task) -> tuple:
    """Failure codes as stored in tensors: 0 = none, then the task's reasons, then "timeout"."""
    cls = task_class(task) if isinstance(task, str) else task
    return ("",) + tuple(cls.failures) + ("timeout",)


def failure_counts(records) -> dict:
    """How often each failure reason occurs in episode records (dicts with a ``"failure"`` name, "" for none);
    the one tally used by evaluation, demo recording and the expert checks."""
    return dict(Counter(r["failure"] for r in records if r["failure"]))

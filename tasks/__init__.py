"""The tasks, one module each; importing this package registers them (``tasks.base.register_task``).

The imports below run in the benchmark's task order, which is the registry's order.
"""
from vitacbullet.tasks.base import (Task, check_task_revision, failure_counts, failure_names, make_task,
                                    register_task, stage_label, task_class, task_names)
from vitacbullet.tasks import tube_collection  # noqa: F401  (imported to register the task)
from vitacbullet.tasks import lightbulb_insertion  # noqa: F401
from vitacbullet.tasks import whiteboard_erasing  # noqa: F401
from vitacbullet.tasks import pencil_sharpening  # noqa: F401

__all__ = ["Task", "register_task", "task_names", "task_class", "make_task", "stage_label",
           "check_task_revision", "failure_names", "failure_counts"]

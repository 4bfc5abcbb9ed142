"""The task API (modelled on ManiSkill) and the task registry.

A task reads load → initialize_episode → evaluate, plus a scripted expert. It owns its objects and
its stage logic; the env owns the rig, cameras, sensors and lighting. ``evaluate()`` is called after
every control step and returns

    {"stages": {name: bool, ...}, "success": bool, "failure": str | None}

Stages latch: once reached they stay reached. ``failure`` is a short human-readable reason
("excessive force", "dropped eraser", ...); a failure ends the episode.

A task registers itself where it is defined, with ``@register_task(...)`` on its class; everything
else (gym ids, CLI help, default demo counts, the benchmark's task order, stage labels) reads the
registry, so adding a task is adding one module.
"""
from __future__ import annotations

from collections import Counter

import numpy as np

from vitacbullet.errors import VitacError, check_choice


class Task:
    name: str = "base"
    sensor: str = "dense"  # the paper's sensor kind for this task
    stages: tuple = ()
    failures: tuple = ()  # the reasons evaluate() may report; "timeout" is added by the env
    max_steps: int = 300
    num_arms: int = 1
    # bumped when the scene or its scoring changes so that demos, checkpoints and results from before
    # are no longer comparable; recorded in meta.json, the checkpoint config and results.json, and
    # training and evaluation refuse a mismatch
    revision: int = 1
    # the expert's own numeric settings, {name: (low, high)}, passed to ``expert(rng, **options)``
    # (``vitacbullet demos --expert-option NAME=VALUE``); none by default
    expert_options: dict = {}
    # the scene's own numeric settings, {name: (low, high)}, for studies that move a randomization away from
    # the task's default (``vitacbullet eval --scene-option NAME=VALUE``); the task reads the chosen ones
    # from ``self.scene`` (VitacEnv sets it; unset = the default scene, byte for byte)
    scene_options: dict = {}
    scene: dict = {}
    # control steps the demos go on past success (VitacEnv's after_success), so a demo does not end
    # mid-motion at the instant the last stage is reached; evaluation still stops at success
    demo_after_success: int = 0
    # DART noise (rad, VitacEnv's action_noise) the demos are recorded with unless told otherwise: a
    # level the expert survives (diagnostics.expert_tolerance), so the demos show recoveries
    demo_action_noise: float = 0.0
    # what a demo's recovery from an error of the kind policies make looks like in the ground truth it
    # records (``recovery_frames``); diagnostics.demo_recoveries counts the demos that show one
    recovery_kind: str = ""

    @classmethod
    def recovery_frames(cls, privileged: dict, stages: dict):
        """One episode's frames (bool array) at which its demo is in an error it recovers from, from its
        privileged ground truth and stage flags ({name: array over frames}); None: not defined here."""
        return None

    # set by register_task
    env_id: str | None = None  # the gymnasium id, None for a task without one
    default_demos: int = 0  # demos recorded when no count is given (the paper's Table 1 counts)
    stage_labels: dict = {}  # stage -> the label the paper's tables print

    def load(self, rig) -> None:
        """Create the scene's bodies once (the env reuses them across episodes)."""
        raise NotImplementedError

    def initialize_episode(self, rng: np.random.Generator, variation: str) -> None:
        """Place and randomize objects for a new episode; the robot is already at home."""
        raise NotImplementedError

    def after_physics_step(self) -> None:
        """Per-physics-step bookkeeping (forces, progress). Optional."""

    def after_control_step(self) -> None:
        """Per-control-step bookkeeping. Optional."""

    def evaluate(self) -> dict:
        raise NotImplementedError

    def privileged(self) -> dict:
        """Ground truth for info/analysis (object poses, forces): never a policy input."""
        return {}

    def expert(self, rng: np.random.Generator):
        """A fresh scripted expert for this episode: a callable ``() -> action`` reading privileged state."""
        raise NotImplementedError

    # helpers shared by tasks
    def _latch(self, flags: dict) -> dict:
        self._stage_state = getattr(self, "_stage_state", {})
        for k, v in flags.items():
            self._stage_state[k] = bool(self._stage_state.get(k, False) or v)
        return dict(self._stage_state)


# short name -> task class, in registration order (the benchmark's task order)
_REGISTRY: dict[str, type] = {}


def register_task(env_id: str | None = None, default_demos: int = 50, stage_labels: dict | None = None):
    """Class decorator: register a :class:`Task` subclass under its ``name``.

    ``env_id``: its gymnasium id (registered by ``vitacbullet.envs``; None: none); ``default_demos``:
    demos recorded when no count is given; ``stage_labels``: stage -> label in the tables (a stage
    without one prints its name).
    """
    labels = dict(stage_labels or {})

    def register(cls):
        if not (isinstance(cls, type) and issubclass(cls, Task)) or cls.name == Task.name:
            raise VitacError(f"register_task: {cls!r} must be a Task subclass with its own `name`")
        if cls.name in _REGISTRY:
            raise VitacError(f"task name {cls.name!r} is already registered (by {_REGISTRY[cls.name].__module__}."
                             f"{_REGISTRY[cls.name].__qualname__}); give the new task another name")
        unknown = set(labels) - set(cls.stages)
        if unknown:
            raise VitacError(f"register_task({cls.name}): stage_labels name stages it does not have: "
                             f"{', '.join(sorted(unknown))}; label only {', '.join(cls.stages)}")
        if isinstance(default_demos, bool) or not isinstance(default_demos, int) or default_demos < 1:
            raise VitacError(f"register_task({cls.name}): default_demos must be an integer >= 1, "
                             f"got {default_demos!r}")
        cls.env_id, cls.default_demos, cls.stage_labels = env_id, default_demos, labels
        _REGISTRY[cls.name] = cls
        return cls

    return register


def task_names() -> tuple:
    """The registered tasks' short names, in registration order (the benchmark's order)."""
    return tuple(_REGISTRY)


def task_class(name: str):
    check_choice("task", name, _REGISTRY)
    return _REGISTRY[name]


def make_task(name: str):
    return task_class(name)()


def stage_label(task: str, stage: str) -> str:
    """The table label of ``task``'s ``stage``; the stage's own name for a task not registered here
    (a report read back from another version)."""
    cls = _REGISTRY.get(task)
    return cls.stage_labels.get(stage, stage) if cls is not None else stage


def check_task_revision(task, revision, what: str, fix: str) -> None:
    """Refuse ``what`` (demos, a checkpoint) made with another revision of ``task``'s scene: a policy
    trained on one version is not a result on the other (``Task.revision``). Datasets of other tasks (a
    user's own recordings, the tests' synthetic ones) have no revision to check."""
    if task not in _REGISTRY:
        return
    now = _REGISTRY[task].revision
    if int(revision) != now:
        raise VitacError(f"{what} was made with revision {revision} of task {task!r}, but this version's "
                         f"{task!r} is revision {now} (docs/tasks.md: the task changed); {fix}")


def failure_names(task) -> tuple:
    """Failure codes as stored in tensors: 0 = none, then the task's reasons, then "timeout"."""
    cls = task_class(task) if isinstance(task, str) else task
    return ("",) + tuple(cls.failures) + ("timeout",)


def failure_counts(records) -> dict:
    """How often each failure reason occurs in episode records (dicts with a ``"failure"`` name, "" for none);
    the one tally used by evaluation, demo recording and the expert checks."""
    return dict(Counter(r["failure"] for r in records if r["failure"]))

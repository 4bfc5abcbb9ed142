"""The task API (modelled on ManiSkill): load → initialize_episode → evaluate, plus a scripted expert.

A task owns its objects and its stage logic; the env owns the rig, cameras, sensors and lighting.
``evaluate()`` is called after every control step and returns

    {"stages": {name: bool, ...}, "success": bool, "failure": str | None}

Stages latch: once reached they stay reached. ``failure`` is a short human-readable reason
("excessive force", "dropped eraser", ...); a failure ends the episode.
"""
from __future__ import annotations

import numpy as np


class Task:
    name: str = "base"
    sensor: str = "dense"  # the paper's sensor kind for this task
    stages: tuple = ()
    failures: tuple = ()  # the reasons evaluate() may report; "timeout" is added by the env
    max_steps: int = 300
    num_arms: int = 1
    # bumped when the scene or its scoring changes so that demos, checkpoints and results from before
    # are no longer comparable; recorded in meta.json, the checkpoint config and results.json, and
    # training and evaluation refuse a mismatch (counted from session 12: the boards before are not)
    revision: int = 1
    # the expert's own numeric settings, {name: (low, high)}, passed to ``expert(rng, **options)``
    # (``vitacbullet demos --expert-option NAME=VALUE``); none by default
    expert_options: dict = {}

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

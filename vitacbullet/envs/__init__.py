"""Environments: gymnasium ids (registered on import) and the torchrl ``make_env``."""
from __future__ import annotations

import gymnasium as gym
from torchrl.envs import TransformedEnv

from vitacbullet.envs.torchrl_env import VitacTorchEnv
from vitacbullet.schema import PADS
from vitacbullet.tasks import task_class, task_names
from vitacbullet.transforms import TactileMotionCorrelation


def register_gym_ids() -> None:
    """Register the gymnasium id of every registered task that has one (idempotent: a task module
    imported after this package calls it again to get its id)."""
    for name in task_names():
        env_id = task_class(name).env_id
        if env_id is not None and env_id not in gym.registry:
            gym.register(id=env_id, entry_point="vitacbullet.envs.base:VitacEnv", kwargs={"task": name})


register_gym_ids()


def make_env(task: str = "whiteboard_erasing", tmc: bool = True, flows: bool = False, **kwargs):
    """A torchrl env for ``task`` (short name), with the TMC transform appended when ``tmc``.

    kwargs go to :class:`vitacbullet.envs.base.VitacEnv` (lighting, variation, camera_hw, tactile_hw,
    control_hz, physics_hz, max_steps, sensor, expert) and ``full_privileged``.
    """
    # torch and torchrl load on first use (cut on purpose): importing this package for the gym ids alone
    # stays light
    env = VitacTorchEnv(task, **kwargs)
    if not tmc:
        return env

    pads = tuple(env.observation_spec["tactile"].keys())
    return TransformedEnv(env, TactileMotionCorrelation(pads=pads, flows=flows))


__all__ = ["make_env", "register_gym_ids", "PADS"]

"""Environments: gymnasium ids (registered on import) and the torchrl ``make_env``."""
from __future__ import annotations

import gymnasium as gym

from vitacbullet.schema import PADS, TASKS

for _name, _id in TASKS.items():
    if _id not in gym.registry:
        gym.register(id=_id, entry_point="vitacbullet.envs.base:VitacEnv", kwargs={"task": _name})


def make_env(task: str = "whiteboard_erasing", tmc: bool = True, flows: bool = False, **kwargs):
    """A torchrl env for ``task`` (short name), with the TMC transform appended when ``tmc``.

    kwargs go to :class:`vitacbullet.envs.base.VitacEnv` (lighting, variation, camera_hw, tactile_hw,
    control_hz, physics_hz, max_steps, sensor, expert) and ``full_privileged``.
    """
    from torchrl.envs import TransformedEnv

    from vitacbullet.envs.torchrl_env import VitacTorchEnv

    env = VitacTorchEnv(task, **kwargs)
    if not tmc:
        return env
    from vitacbullet.transforms import TactileMotionCorrelation

    pads = tuple(env.observation_spec["tactile"].keys())
    return TransformedEnv(env, TactileMotionCorrelation(pads=pads, flows=flows))


__all__ = ["make_env", "PADS"]

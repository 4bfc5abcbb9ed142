"""The torchrl side: a native ``EnvBase`` around the gymnasium env, and ``make_env``.

A native EnvBase (rather than GymWrapper) keeps exact uint8 ``Bounded`` image specs, passes reset
options straight through, and maps the nested info dict onto the key schema:
``("stage", name)`` bool, ``"success"`` bool, ``"failure"`` int (index into ``env.failures``;
0 = none) and ``("privileged", name)`` tensors. Large privileged fields (the marker displacement
fields) are left out unless ``full_privileged=True``.
"""
from __future__ import annotations

import numpy as np
import torch
from tensordict import TensorDict
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from vitacbullet.envs.base import VitacEnv
from vitacbullet.tasks import failure_names

_SMALL = 64


def episode_seed(seed: int, attempt: int) -> int:
    """The env seed of demo/eval episode ``attempt`` of a run seeded ``seed`` (independent streams)."""
    return int(np.random.SeedSequence([int(seed), int(attempt)]).generate_state(1)[0])  # privileged entries with more elements than this are "large"


def _bool_spec():
    return Categorical(2, shape=(), dtype=torch.bool)


class VitacTorchEnv(EnvBase):
    def __init__(self, task: str = "whiteboard_erasing", full_privileged: bool = False, device="cpu",
                 attempt_schedule: dict | None = None, **env_kwargs):
        """``attempt_schedule = {"seed": S, "first": w, "stride": W, "skip": [...]}`` makes reset number j use
        episode attempt ``first + j*stride`` (skipping finished ones) seeded by ``episode_seed(S, attempt)``:
        each demo attempt is reproducible on its own, whatever the worker count or a resume."""
        super().__init__(device=device, batch_size=torch.Size([]))
        self.gym_env = VitacEnv(task, **env_kwargs)
        self._schedule = None if attempt_schedule is None else dict(attempt_schedule)
        self._next_attempt = None if attempt_schedule is None else int(attempt_schedule["first"])
        self._attempt = -1
        self.failures = failure_names(type(self.gym_env.task))
        self._seed, self._pending_seed = None, None
        # one reset discovers the privileged fields and their shapes
        _, info = self.gym_env.reset(seed=0)
        self._priv_keys = [k for k, v in info["privileged"].items()
                           if full_privileged or np.asarray(v).size <= _SMALL]
        ospace = self.gym_env.observation_space
        obs = Composite(
            pixels=Composite({k: Bounded(0, 255, shape=s.shape, dtype=torch.uint8) for k, s in ospace["pixels"].items()}),
            tactile=Composite({k: Bounded(0, 255, shape=s.shape, dtype=torch.uint8) for k, s in ospace["tactile"].items()}),
            proprio=Unbounded(shape=ospace["proprio"].shape, dtype=torch.float32),
            stage=Composite({s: _bool_spec() for s in self.gym_env.task.stages}),
            success=_bool_spec(),
            failure=Categorical(len(self.failures), shape=(), dtype=torch.int64),
            privileged=Composite({**{k: Unbounded(shape=np.asarray(info["privileged"][k]).shape,
                                                  dtype=self._dtype(info["privileged"][k]))
                                     for k in self._priv_keys},
                                  "attempt": Unbounded(shape=(), dtype=torch.int64)}),
        )
        self.observation_spec = obs
        a = self.gym_env.action_space
        self.action_spec = Bounded(torch.as_tensor(a.low), torch.as_tensor(a.high), shape=a.shape, dtype=torch.float32)
        self.reward_spec = Unbounded(shape=(1,), dtype=torch.float32)
        self.done_spec = Composite({k: Categorical(2, shape=(1,), dtype=torch.bool)
                                    for k in ("done", "terminated", "truncated")})

    @property
    def task(self):
        return self.gym_env.task

    @staticmethod
    def _dtype(v):
        v = np.asarray(v)
        if v.dtype == np.bool_:
            return torch.bool
        return torch.int64 if np.issubdtype(v.dtype, np.integer) else torch.float32

    def _obs_td(self, obs, info) -> dict:
        failure = info["failure"]
        if failure not in self.failures:  # an undeclared reason is a task bug: say which
            raise RuntimeError(f"task {self.task.name} reported undeclared failure {failure!r}")
        priv = {k: torch.as_tensor(np.asarray(info["privileged"][k]), dtype=self._dtype(info["privileged"][k]))
                for k in self._priv_keys}
        priv["attempt"] = torch.tensor(self._attempt, dtype=torch.int64)
        return {
            "pixels": {k: torch.from_numpy(np.ascontiguousarray(v)) for k, v in obs["pixels"].items()},
            "tactile": {k: torch.from_numpy(np.ascontiguousarray(v)) for k, v in obs["tactile"].items()},
            "proprio": torch.from_numpy(obs["proprio"]),
            "stage": {k: torch.tensor(bool(v)) for k, v in info["stage"].items()},
            "success": torch.tensor(info["success"]),
            "failure": torch.tensor(self.failures.index(failure)),
            "privileged": priv,
        }

    def _reset(self, tensordict=None, **kwargs):
        seed, self._pending_seed = self._pending_seed, None
        if self._schedule is not None:
            skip = set(self._schedule.get("skip", ()))
            while self._next_attempt in skip:
                self._next_attempt += self._schedule["stride"]
            self._attempt = self._next_attempt
            self._next_attempt += self._schedule["stride"]
            seed = episode_seed(self._schedule["seed"], self._attempt)
        obs, info = self.gym_env.reset(seed=seed, options=kwargs.get("options"))
        f = torch.zeros(1, dtype=torch.bool)
        return TensorDict({**self._obs_td(obs, info), "done": f, "terminated": f.clone(), "truncated": f.clone()}, [])

    def _step(self, tensordict):
        action = tensordict["action"].detach().cpu().numpy()
        obs, reward, term, trunc, info = self.gym_env.step(action)
        return TensorDict({**self._obs_td(obs, info), "reward": torch.tensor([reward], dtype=torch.float32),
                           "terminated": torch.tensor([term]), "truncated": torch.tensor([trunc]),
                           "done": torch.tensor([term or trunc])}, [])

    def _set_seed(self, seed):
        # the next reset re-seeds the gymnasium env; later resets continue its generator
        self._pending_seed = None if seed is None else int(seed)

    def render(self):
        return self.gym_env.render()

    def close(self, *, raise_if_closed: bool = True):
        self.gym_env.close()
        super().close(raise_if_closed=raise_if_closed)

"""A tiny torchrl env emitting synthetic tactile images, for testing transforms without the real simulator.

Each episode draws a marker pattern per pad and presses, holds, releases and slides a virtual indenter,
so frames show making/stable/releasing/sliding motion. ``max_steps`` differs between instances so that
batched envs reset partially. Factories are module-level so they pickle under spawn.
"""
from __future__ import annotations

import numpy as np
import torch
from tensordict import TensorDict
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from vitacbullet.tactile.synthetic import MarkerPattern, gaussian_shear, imprint_height, radial_dilation

HW = (48, 64)


def press_profile(t: int) -> tuple[float, float]:
    """(press amplitude px, slide offset px) at step t of a 12-step cycle: 2 none, 3 making, 2 stable,
    3 releasing, 2 sliding (pressed)."""
    c = t % 12
    if c < 2:
        return 0.0, 0.0
    if c < 5:
        return 0.6 * (c - 1), 0.0
    if c < 7:
        return 1.8, 0.0
    if c < 10:
        return 1.8 - 0.6 * (c - 6), 0.0
    return 1.2, 0.5 * (c - 9)


class SyntheticTactileEnv(EnvBase):
    def __init__(self, max_steps: int = 10, hw=HW, device="cpu"):
        super().__init__(device=device, batch_size=torch.Size([]))
        self.max_steps, self.hw = int(max_steps), tuple(hw)
        self.rng = np.random.default_rng(0)
        img = Bounded(0, 255, shape=(*self.hw, 3), dtype=torch.uint8)
        self.observation_spec = Composite(tactile=Composite(left=img, right=img.clone()),
                                          step=Unbounded(shape=(1,), dtype=torch.int64))
        self.action_spec = Bounded(-1.0, 1.0, shape=(1,), dtype=torch.float32)
        self.reward_spec = Unbounded(shape=(1,))
        self.done_spec = Composite(**{k: Categorical(2, shape=(1,), dtype=torch.bool)
                                      for k in ("done", "terminated", "truncated")})

    def _obs(self):
        h, w = self.hw
        amp, slide = press_profile(self.t)
        out = {}
        for pad in ("left", "right"):
            cx, cy = self.centre[pad]
            disp = radial_dilation(self.hw, amp, 0.18 * w, (cx, cy))
            disp = disp + gaussian_shear(self.hw, slide, 0.2 * w, (cx, cy), self.angle[pad])
            hgt = imprint_height(self.hw, 2.0 * amp, 0.15 * w, (cx, cy))
            out[pad] = torch.from_numpy(self.patterns[pad].render(disp, hgt, shading_gain=200.0))
        return {"tactile": out, "step": torch.tensor([self.t])}

    def _reset(self, tensordict, **kwargs):
        h, w = self.hw
        self.t = 0
        self.patterns = {p: MarkerPattern("dense" if p == "left" else "sparse", self.hw, self.rng) for p in ("left", "right")}
        self.centre = {p: tuple(self.rng.uniform([0.35 * w, 0.35 * h], [0.65 * w, 0.65 * h])) for p in ("left", "right")}
        self.angle = {p: float(self.rng.uniform(-np.pi, np.pi)) for p in ("left", "right")}
        f = torch.zeros(1, dtype=torch.bool)
        return TensorDict({**self._obs(), "done": f, "terminated": f.clone(), "truncated": f.clone()}, [])

    def _step(self, tensordict):
        self.t += 1
        tr = torch.tensor([self.t >= self.max_steps])
        return TensorDict({**self._obs(), "reward": torch.zeros(1), "terminated": torch.zeros(1, dtype=torch.bool),
                           "truncated": tr, "done": tr.clone()}, [])

    def _set_seed(self, seed):
        self.rng = np.random.default_rng(seed)


def make_env(max_steps: int = 10):
    return SyntheticTactileEnv(max_steps)


def make_tmc_env(max_steps: int = 10, flows: bool = True):
    """The transform inside each worker (ParallelEnv of TransformedEnv)."""
    from torchrl.envs import TransformedEnv

    from vitacbullet.transforms import TactileMotionCorrelation

    return TransformedEnv(SyntheticTactileEnv(max_steps), TactileMotionCorrelation(flows=flows))

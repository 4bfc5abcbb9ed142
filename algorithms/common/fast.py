"""The training step's speed paths, and ``plain()``, the switch back to the paths they replace.

Each fast path computes what its plain path computes (tests/test_speed.py checks it); ``vitacbullet
bench --only policies`` times both in one run (docs/speed.md). On one CPU thread at the ``cpu`` preset:

- ``Dropout``: the keep mask from NumPy's PCG64 instead of torch's ``bernoulli_``, which costs about
  4 ns an element on CPU (mt19937): a fifth of a ViTacMotor forward pass went to its dropout masks.
  Each call seeds PCG64 with one draw from torch's generator, so ``torch.manual_seed`` and a resumed
  run's saved RNG state decide the masks as before (deterministic, bit-exact resume). The drop
  probability is quantized to 1/65536 (0.1 is 0.100006). Off the CPU it is ``nn.Dropout``.
- ``make_optimizer``: AdamW's fused kernel (one pass over all weights) instead of ``foreach``, which
  on CPU falls back to a Python loop of a dozen ops per weight tensor.
- DP's image preprocessing resizes uint8 images before the float conversion (``rgb_image`` in
  encoders.py, the ACT family's path already); under ``plain()`` it converts first.
"""
from __future__ import annotations

import contextlib

import numpy as np
import torch
from torch import nn

_PLAIN = False


@contextlib.contextmanager
def plain():
    """Within the block, every speed path of this module takes the plain path it replaces."""
    global _PLAIN
    before, _PLAIN = _PLAIN, True
    try:
        yield
    finally:
        _PLAIN = before


def is_plain() -> bool:
    return _PLAIN


class Dropout(nn.Dropout):
    """``nn.Dropout`` with its keep mask drawn by PCG64 on CPU (see the module docstring)."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if not self.training or self.p == 0 or x.device.type != "cpu" or _PLAIN or self.inplace:
            return super().forward(x)
        if self.p >= 1:
            return x * 0
        drop = round(self.p * 65536)
        seed = int(torch.randint(0, 2 ** 62, (1,)))
        bits = np.random.Generator(np.random.PCG64(seed)).integers(-32768, 32768, tuple(x.shape), dtype=np.int16)
        mask = (torch.from_numpy(bits) >= drop - 32768).to(x.dtype).mul_(65536 / (65536 - drop))
        return x * mask


def make_optimizer(param_groups, lr: float, weight_decay: float) -> torch.optim.AdamW:
    """The training loop's AdamW over ``param_groups`` (fused; ``foreach`` under ``plain()``)."""
    kind = {"foreach": True} if _PLAIN else {"fused": True}
    return torch.optim.AdamW(param_groups, lr=lr, weight_decay=weight_decay, **kind)

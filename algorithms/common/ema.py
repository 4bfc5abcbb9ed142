"""Exponential moving average of a module's parameters, stored as buffers of this module.

Keeping the averaged weights as *buffers* of the policy (not a second copy of the parameters) means
they travel inside ``model.safetensors`` with no extra checkpoint file, ``--resume`` restores them with
``load_state_dict``, and the optimizer never sees them.

Decay schedule (Diffusion Policy's reference "EMA warmup"), with ``optimization_step`` the number of
updates already made (0 for the first): ``k = optimization_step − update_after_step − 1``; decay = 0
while k ≤ 0 (so the first two updates copy the weights), otherwise
``clamp(1 − (1 + k/inv_gamma)^−power, min_decay, max_decay)``, with power 0.75 and max 0.9999.
Update: ``ema ← decay·ema + (1 − decay)·param``.
"""
from __future__ import annotations

import torch
from torch import nn


def ema_decay(step: int, power: float = 0.75, inv_gamma: float = 1.0, min_decay: float = 0.0,
              max_decay: float = 0.9999, update_after_step: int = 0) -> float:
    """Decay of the update made after ``step`` earlier updates."""
    k = step - update_after_step - 1
    if k <= 0:
        return 0.0
    value = 1 - (1 + k / inv_gamma) ** -power
    return max(min_decay, min(value, max_decay))


def _buffer_name(param_name: str) -> str:
    return param_name.replace(".", "__")  # buffer names cannot contain dots


class EMA(nn.Module):
    """Shadow copy of ``model``'s trainable parameters; ``update(model)`` once per optimizer step."""

    def __init__(self, model: nn.Module, power: float = 0.75, inv_gamma: float = 1.0, min_decay: float = 0.0,
                 max_decay: float = 0.9999, update_after_step: int = 0):
        super().__init__()
        self.kw = dict(power=power, inv_gamma=inv_gamma, min_decay=min_decay, max_decay=max_decay,
                       update_after_step=update_after_step)
        self.names = [n for n, p in model.named_parameters() if p.requires_grad]
        for n, p in model.named_parameters():
            if p.requires_grad:
                self.register_buffer(_buffer_name(n), p.detach().clone())
        # Number of updates so far; a buffer so it is saved and restored with the weights.
        self.register_buffer("step", torch.zeros((), dtype=torch.long))

    def decay(self) -> float:
        """The decay the next ``update`` will use."""
        return ema_decay(int(self.step), **self.kw)

    @torch.no_grad()
    def update(self, model: nn.Module) -> float:
        d = self.decay()
        params = dict(model.named_parameters())
        for n in self.names:
            self.get_buffer(_buffer_name(n)).lerp_(params[n].detach(), 1 - d)
        self.step += 1
        return d

    def averaged(self) -> dict[str, torch.Tensor]:
        """Parameter name -> averaged tensor, ready for ``torch.func.functional_call``."""
        return {n: self.get_buffer(_buffer_name(n)) for n in self.names}

    @torch.no_grad()
    def copy_to(self, model: nn.Module) -> None:
        params = dict(model.named_parameters())
        for n in self.names:
            params[n].copy_(self.get_buffer(_buffer_name(n)))

"""The policy contract every method implements (DESIGN.md).

A batch is a TensorDict in the shared key schema (vitacbullet.schema) with a batch dimension,
plus ``action_chunk`` (B, K, A) and ``action_is_pad`` (B, K) for chunked training targets.

- ``loss(batch) -> TensorDict`` of scalar ``loss_*`` entries; their sum is optimized.
- ``act(td) -> td`` with ``"action"`` (B, A) set; batched over envs; keeps an action executor
  (chunk queue or temporal ensembling) per env row.
- ``reset(env_ids=None)`` clears the executor state (all rows, or the given ones).
- ``config`` is a JSON-serializable dict stored in the checkpoint's config.json.
"""
from __future__ import annotations

from torch import nn


class Policy(nn.Module):
    name: str = "base"

    def loss(self, batch):  # pragma: no cover - interface
        raise NotImplementedError

    def act(self, td):  # pragma: no cover - interface
        raise NotImplementedError

    def reset(self, env_ids=None):  # pragma: no cover - interface
        raise NotImplementedError

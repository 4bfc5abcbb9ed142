"""Action executors: turn predicted action chunks into one action per env step, batched over envs.

- ``ChunkQueue(n)``: run the first n actions of a chunk open-loop, query again when a row's queue is empty.
- ``TemporalEnsemble(K, coeff)``: query every step; the action for step t averages every stored chunk's
  prediction for t with weights exp(−coeff·i), i = 0 the OLDEST prediction (ACT, Zhao et al. 2023).
  With ``scale`` σ > 0 each action dimension's weights are also multiplied by exp(−½ (d/σ)²), d the
  prediction's distance from the NEWEST chunk's (a bilateral filter in time): stored chunks that agree
  with the newest are averaged (a policy's noise), those that disagree by more than about σ drop out
  (a stale prediction, or a reaction the newest chunk has and the older ones had not).

Both keep per-row state; ``reset(env_ids)`` clears rows (None = all; ids or a boolean row mask). ``ChunkPolicy`` is the mixin
giving any chunk-predicting policy ``act(td)`` and ``reset()`` on top of
``predict_chunk(td) -> (B, K, A)`` (actions in env units).
"""
from __future__ import annotations

import math

import torch
from tensordict import TensorDict

from vitacbullet.data.dataset import first_frame_key, key_tuple
from vitacbullet.errors import VitacError

ENSEMBLE_COEFF = 0.01  # ACT's temporal-ensemble coefficient: nearly a plain mean over the stored chunks


def _rows(env_ids) -> torch.Tensor:
    """Row indices from a list/tensor of ids or a boolean mask over rows."""
    t = torch.as_tensor(env_ids)
    return torch.nonzero(t.flatten()).flatten() if t.dtype == torch.bool else t.long().flatten()


class ChunkQueue:
    def __init__(self, n_action_steps: int):
        self.n = int(n_action_steps)
        self.queue = None  # (B, n, A)
        self.pos = None  # (B,) next index into the queue; n = empty

    def reset(self, env_ids=None):
        if self.pos is None:
            return
        if env_ids is None:
            self.queue = self.pos = None
        else:
            self.pos[_rows(env_ids)] = self.n

    def __call__(self, batch_size: int, predict) -> torch.Tensor:
        if self.pos is None or self.pos.shape[0] != batch_size:
            self.pos, self.queue = torch.full((batch_size,), self.n, dtype=torch.long), None
        rows = torch.nonzero(self.pos >= self.n).flatten()
        if len(rows):
            chunk = predict(rows)[:, :self.n]
            if chunk.shape[1] < self.n:
                raise VitacError(f"n_action_steps {self.n} exceeds the chunk size {chunk.shape[1]}; lower it")
            if self.queue is None:
                self.queue = chunk.new_zeros(batch_size, self.n, chunk.shape[-1])
            self.queue[rows] = chunk
            self.pos[rows] = 0
        action = self.queue[torch.arange(batch_size), self.pos]
        self.pos += 1
        return action


class TemporalEnsemble:
    def __init__(self, chunk_size: int, coeff: float = ENSEMBLE_COEFF, scale: float = 0.0):
        if not (math.isfinite(scale) and scale >= 0):
            raise VitacError(f"the ensemble's scale must be a number >= 0 (0: off), got {scale}")
        self.k, self.coeff, self.scale = int(chunk_size), float(coeff), float(scale)
        self.buf = None  # (B, K, K, A): buf[b, j] = chunk predicted j steps ago
        self.count = None  # (B,) valid chunks in buf

    def reset(self, env_ids=None):
        if self.count is None:
            return
        if env_ids is None:
            self.buf = self.count = None
        else:
            self.count[_rows(env_ids)] = 0

    def __call__(self, batch_size: int, predict) -> torch.Tensor:
        chunk = predict(torch.arange(batch_size))
        if chunk.shape[1] != self.k:
            raise VitacError(f"temporal ensembling expects chunks of {self.k} actions, got {chunk.shape[1]}")
        if self.buf is None or self.buf.shape[0] != batch_size:
            self.buf = chunk.new_zeros(batch_size, self.k, self.k, chunk.shape[-1])
            self.count = torch.zeros(batch_size, dtype=torch.long)
        self.buf = torch.roll(self.buf, 1, dims=1)
        self.buf[:, 0] = chunk
        self.count = (self.count + 1).clamp(max=self.k)
        j = torch.arange(self.k)
        preds = self.buf[:, j, j]  # (B, K, A): chunk j's action for the current step
        age_rank = self.count[:, None] - 1 - j[None]  # 0 = oldest valid chunk
        w = torch.exp(-self.coeff * age_rank.clamp(min=0).to(chunk.dtype)) * (age_rank >= 0)
        w = w[..., None].expand_as(preds)
        if self.scale > 0:  # per dimension; the newest chunk's own weight stays exp(-coeff·age)
            w = w * torch.exp(-0.5 * ((preds - preds[:, :1]) / self.scale) ** 2)
        return (preds * w).sum(1) / w.sum(1)


def make_executor(kind: str, chunk_size: int, n_action_steps: int = 0, coeff: float = ENSEMBLE_COEFF,
                  scale: float = 0.0):
    if kind == "ensemble":
        return TemporalEnsemble(chunk_size, coeff, scale)
    if kind == "queue":
        return ChunkQueue(n_action_steps or chunk_size)
    raise VitacError(f"unknown executor {kind!r}; choose 'ensemble' or 'queue'")


def _check_finite(td: TensorDict, keys, what: str):
    for k in keys:
        v = td.get(k)
        if v.is_floating_point() and not bool(torch.isfinite(v).all()):
            raise VitacError(f"{what} {k!r} contains NaN or inf; check the env/sensor output before calling act()")


class FirstFrames:
    """Online reference frames: per env row, the first observation of ``keys`` since that row's reset.

    ``attach(obs)`` stores the frames of rows that have none yet and sets ``first_frame_key(k)`` in ``obs``,
    which is what training reads from the episode's first frame (``dataset.add_first_frames``).
    """

    def __init__(self, keys):
        self.keys, self.frames, self.have = list(keys), None, None

    def reset(self, env_ids=None):
        if env_ids is None or self.have is None:
            self.frames = self.have = None
        else:
            self.have[_rows(env_ids)] = False

    def attach(self, obs: TensorDict) -> TensorDict:
        b = obs.batch_size[0]
        if self.have is None or self.have.shape[0] != b:
            self.frames, self.have = obs.select(*self.keys).clone(), torch.ones(b, dtype=torch.bool)
        elif not bool(self.have.all()):
            rows = torch.nonzero(~self.have).flatten()
            self.frames[rows] = obs.select(*self.keys)[rows]
            self.have[rows] = True
        for k in self.keys:
            obs.set(first_frame_key(k), self.frames.get(k))
        return obs


class ChunkPolicy:
    """Mixin: act/reset for a policy with ``config`` (obs_keys, obs_shapes, executor…)
    and ``predict_chunk(td) -> (B, K, A)``. Keys in ``config["ref_keys"]`` also reach ``predict_chunk``
    with their reference frame (``FirstFrames``)."""

    executor = None
    first_frames = None

    def set_executor(self, kind: str | None = None, n_action_steps: int | None = None,
                     ensemble_coeff: float | None = None, ensemble_scale: float | None = None):
        """Choose how chunks are executed (eval may override the config's default). ``ensemble_coeff``:
        the temporal ensemble's weight exp(−coeff·i) over its chunks, i = 0 the oldest; ACT's 0.01 is
        nearly a plain mean of up to K chunks, a negative value favours the newest (faster reaction).
        ``ensemble_scale`` σ (env units, 0 = off): the bilateral weights of ``TemporalEnsemble``."""
        c = self.config
        c["executor"] = kind or c.get("executor", "queue")
        if n_action_steps is not None:
            c["n_action_steps"] = int(n_action_steps)
        if ensemble_coeff is not None:
            if not math.isfinite(ensemble_coeff):
                raise VitacError(f"ensemble_coeff must be a finite number, got {ensemble_coeff}")
            if c["executor"] != "ensemble":
                raise VitacError(f"ensemble_coeff weights the temporal ensemble; this policy's executor is "
                                 f"{c['executor']!r}: add --executor ensemble or drop --ensemble-coeff")
            c["ensemble_coeff"] = float(ensemble_coeff)
        if ensemble_scale is not None:
            if not (math.isfinite(ensemble_scale) and ensemble_scale >= 0):
                raise VitacError(f"ensemble_scale must be a number >= 0 (0: off), got {ensemble_scale}")
            if c["executor"] != "ensemble":
                raise VitacError(f"ensemble_scale weights the temporal ensemble; this policy's executor is "
                                 f"{c['executor']!r}: add --executor ensemble or drop --ensemble-scale")
            c["ensemble_scale"] = float(ensemble_scale)
        self.executor = make_executor(c["executor"], c["chunk_size"], c.get("n_action_steps", 0),
                                      c.get("ensemble_coeff", ENSEMBLE_COEFF), c.get("ensemble_scale", 0.0))

    def reset(self, env_ids=None, seeds=None):
        """``seeds`` (per reset row) is for policies that sample; the ACT family's inference is deterministic."""
        if self.executor is not None:
            self.executor.reset(env_ids)
        if self.first_frames is not None:
            self.first_frames.reset(env_ids)

    @torch.no_grad()
    def act(self, td: TensorDict) -> TensorDict:
        """Set ``td["action"]`` (B, A) (or (A,) for an unbatched td) from the executor."""
        keys = [key_tuple(k) for k in self.config["obs_keys"]]
        missing = [k for k in keys if k not in td.keys(include_nested=True)]
        if missing:
            raise VitacError(f"act() got no {missing} (needed by this policy); pass the env's observation td")
        unbatched = td.batch_dims == 0
        obs = td.select(*keys)
        if unbatched:
            obs = obs.unsqueeze(0)
        _check_finite(obs, keys, "observation")
        if self.executor is None:
            self.set_executor()
        obs = obs.to(self.device)
        if self.config.get("ref_keys"):
            if self.first_frames is None:
                self.first_frames = FirstFrames([key_tuple(k) for k in self.config["ref_keys"]])
            obs = self.first_frames.attach(obs)
        was_training = self.training
        self.eval()
        try:
            action = self.executor(obs.batch_size[0],
                                   lambda rows: predict_rows(lambda r: self.predict_chunk(obs[r:r + 1]), rows))
        finally:
            self.train(was_training)
        if not bool(torch.isfinite(action).all()):
            raise VitacError("the policy produced NaN/inf actions; the checkpoint is likely diverged "
                             "(check the training loss curve) or its normalization stats are broken")
        action = action.to(td.device or "cpu")  # the env runs on the CPU
        td.set("action", action[0] if unbatched else action)
        return td


def predict_rows(predict_row, rows) -> torch.Tensor:
    """Chunks for ``rows``, one row at a time: ``predict_row(r)`` gives row r's chunk (1, K, A).

    Why not one batched call: a GEMM's rounding depends on the batch size (1e-7 here), and contact
    dynamics amplify that to millimetres within a few steps, so an episode's outcome would depend on
    which other episodes shared its batch (the worker count, a resume). Row by row, it does not.
    """
    return torch.cat([predict_row(int(r)) for r in rows], 0)


def exp_weights(n: int, coeff: float = ENSEMBLE_COEFF) -> torch.Tensor:
    """Normalized ensembling weights for n predictions, oldest first (for tests and docs)."""
    w = torch.tensor([math.exp(-coeff * i) for i in range(n)])
    return w / w.sum()

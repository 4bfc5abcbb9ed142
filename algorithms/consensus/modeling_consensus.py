"""Policy Consensus (Chen et al. 2025, "Multi-Modal Manipulation via Multi-Modal Policy Consensus").

One diffusion expert per modality (vision: cameras + proprio; touch: tactile maps + proprio), each a
``DiffusionNet``; the touch expert's pad encoders also read magnitude features (``touch_magnitude``).
A router MLP over the concatenated expert features gives one logit per expert, once per observation
(not per diffusion step); the combined noise prediction Σ softmax(w)_i · ε_i is trained end to end
(soft gating). ``PolicyConsensus.compose`` builds the fixed-weight composition of
separately trained ``dp`` experts instead (no router), which must share one action normalization.
"""
from __future__ import annotations

import dataclasses

import torch
from torch import nn

from vitacbullet.algorithms.common.base import register_policy
from vitacbullet.algorithms.consensus.configuration_consensus import ConsensusConfig
from vitacbullet.algorithms.diffusion.configuration_diffusion import DiffusionConfig
from vitacbullet.algorithms.diffusion.modeling_diffusion import DiffusionNet, DiffusionPolicy, DiffusionPolicyBase
from vitacbullet.errors import VitacError
from vitacbullet.training import checkpoint

# Fields composed experts must agree on (shared sampler, horizons, preprocessing, action space).
SHARED_FIELDS = ("n_obs_steps", "horizon", "n_action_steps", "num_train_steps", "beta_schedule", "prediction",
                 "clip_sample", "clip_range", "image_size", "crop_size", "tactile_size", "action_dim", "proprio_dim",
                 "use_proprio")


def _expert_config(cfg: ConsensusConfig, modality: str) -> DiffusionConfig:
    names = {f.name for f in dataclasses.fields(DiffusionConfig)}
    base = {k: v for k, v in cfg.to_dict().items() if k in names}
    if modality == "vision":
        base["tactile_repr"] = "none"
    else:
        base["cameras"] = []
    return DiffusionConfig.from_dict(base)


class ConsensusNet(nn.Module):
    """Experts plus a router (or fixed weights); ``encode``/``denoise`` like ``DiffusionNet``."""

    def __init__(self, cfg: ConsensusConfig):
        super().__init__()
        if cfg.expert_configs:
            cfgs = [DiffusionConfig.from_dict({**DiffusionConfig.legacy_defaults,
                                               **{k: v for k, v in c.items() if k != "policy"}})
                    for c in cfg.expert_configs]
            self.modalities = [f"expert{i}" for i in range(len(cfgs))]
        else:
            cfgs = [_expert_config(cfg, m) for m in cfg.experts]
            self.modalities = list(cfg.experts)
        self.experts = nn.ModuleList(DiffusionNet(c) for c in cfgs)
        self.keys = []
        for e in self.experts:
            self.keys += [k for k in e.keys if k not in self.keys]
        if cfg.expert_configs:
            self.router = None
            self.register_buffer("fixed_weights", torch.tensor(cfg.fixed_weights, dtype=torch.float32))
        else:
            feat = sum(e.cond_dim for e in self.experts)
            self.router = nn.Sequential(nn.Linear(feat, cfg.router_hidden), nn.Mish(),
                                        nn.Linear(cfg.router_hidden, len(self.experts)))

    def encode(self, obs: dict):
        conds = [e.encode(obs) for e in self.experts]
        if self.router is None:
            w = self.fixed_weights.expand(conds[0].shape[0], -1)
        else:
            w = self.router(torch.cat(conds, -1)).softmax(-1)
        return conds, w

    def denoise(self, x_t, t, enc):
        conds, w = enc
        eps = 0
        for i, (expert, cond) in enumerate(zip(self.experts, conds)):
            eps = eps + w[:, i, None, None] * expert.denoise(x_t, t, cond)
        return eps


@register_policy("policy_consensus")
class PolicyConsensus(DiffusionPolicyBase):
    config_class = ConsensusConfig

    def build_model(self, cfg):
        return ConsensusNet(cfg)

    @torch.no_grad()
    def expert_weights(self, hist) -> torch.Tensor:
        """Per-observation expert weights (B, n_experts) for histories (B, n_obs) — for analysis."""
        model = self.inference_model()
        return model.encode(self._encoder_inputs(hist, "observation", train=False))[1]

    @classmethod
    def compose(cls, experts, weights) -> "PolicyConsensus":
        """Fixed-weight composition Σ w_i ε_i of separately trained ``dp`` policies (or checkpoint dirs).

        Each expert contributes its EMA weights when it has them. Weights are used as given (Σ w = 1
        keeps the ε scale; other sums act like guidance).
        """
        experts = [_load_expert(e) for e in experts]
        weights = [float(w) for w in weights]
        if len(experts) < 1 or len(weights) != len(experts):
            raise VitacError(f"compose needs one weight per expert; got {len(experts)} experts, {len(weights)} weights")
        first = experts[0].cfg
        for i, e in enumerate(experts[1:], 1):
            diff = [f for f in SHARED_FIELDS if getattr(e.cfg, f) != getattr(first, f)]
            if diff:
                raise VitacError(f"expert {i} differs from expert 0 in {diff}; train the experts with the same "
                                 "horizons, sampler, image sizes and action space")
            for norm in ("action_norm", "proprio_norm"):
                a, b = getattr(experts[0], norm), getattr(e, norm)
                if not (torch.allclose(a.shift, b.shift, atol=1e-5) and torch.allclose(a.scale, b.scale, atol=1e-5)):
                    raise VitacError(f"expert {i} has a different {norm.replace('_norm', '')} normalization than "
                                     "expert 0; composed experts must be trained on the same dataset")
        cameras = []
        for e in experts:
            cameras += [c for c in e.cfg.cameras if c not in cameras]
        reprs = [e.cfg.tactile_repr for e in experts if e.cfg.tactile_repr != "none"]
        shared = {f: getattr(first, f) for f in SHARED_FIELDS}
        cfg = ConsensusConfig(preset=first.preset, cameras=tuple(cameras), tactile_repr=reprs[0] if reprs else "none",
                              expert_configs=[e.cfg.to_dict() for e in experts], fixed_weights=weights,
                              use_ema=False, num_inference_steps=first.num_inference_steps, sampler=first.sampler,
                              **shared)
        shapes = {}
        for e in experts:
            shapes.update(e.config.get("obs_shapes", {}))
        policy = cls(cfg, dict(experts[0].config.get("train", {})), shapes, experts[0].config.get("task"))
        for mine, e in zip(policy.model.experts, experts):
            mine.load_state_dict(e.inference_model().state_dict())
        policy.action_norm.load_state_dict(experts[0].action_norm.state_dict())
        policy.proprio_norm.load_state_dict(experts[0].proprio_norm.state_dict())
        for e in experts:
            if e.cfg.tactile_repr == "tmc":
                policy.tmc_scale.copy_(e.tmc_scale)
            if e.cfg.tactile_repr == "cumulative":
                policy.flow_scale.copy_(e.flow_scale)
        policy.config["normalization"] = experts[0].config.get("normalization")
        return policy


def _load_expert(e) -> DiffusionPolicy:
    if isinstance(e, DiffusionPolicy):
        return e
    if isinstance(e, DiffusionPolicyBase):
        raise VitacError(f"compose takes dp experts, got {e.name!r}")
    # the checkpoint format belongs to the training package, which imports the policies: cut on purpose

    policy = checkpoint.load_policy(e)
    if not isinstance(policy, DiffusionPolicy):
        raise VitacError(f"checkpoint {e} holds a {getattr(policy, 'name', type(policy).__name__)!r} policy; "
                         "compose takes dp checkpoints")
    return policy

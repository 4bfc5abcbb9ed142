"""ACT (Zhao et al. 2023) as a CVAE policy: ACT*, ACT + T and TactileACT; ViTacMotor builds on it.

Forward pass: images → ResNet-18 (per modality) → 1×1 conv → tokens with 2D sine positions; a touch
pad's tokens also get its log-scale magnitude features added (``touch_magnitude``; ACT + T concatenates
them to the pooled tactile feature in the state input); [z, proprio] state tokens; a DETR post-norm transformer encoder (ViTacMotor swaps in its fusion
encoder, algorithms/vitacmotor/); an ACT decoder whose K learned queries cross-attend the
encoder output and regress the normalized action chunk. Training: L1 over valid (non-padded)
entries + β·KL (summed over latent dims, mean over batch); z = 0 at inference.

The CVAE encoder sees [CLS, proprio, action chunk] with padded steps masked out (as ACT does).
"""
from __future__ import annotations

import math

import torch
from tensordict import TensorDict
from torch import nn

from vitacbullet.algorithms.act.configuration_act import ACTConfig
from vitacbullet.algorithms.common.base import Policy, register_policy, subsample
from vitacbullet.algorithms.common.encoders import ResNet18, resize, rgb_image
from vitacbullet.algorithms.common.fast import Dropout
from vitacbullet.algorithms.common.executor import ChunkPolicy
from vitacbullet.algorithms.common.magnitude import TouchMagnitude
from vitacbullet.algorithms.common.normalize import Normalizer
from vitacbullet.algorithms.common.transformer import detr_encoder, ffn_block
from vitacbullet.data.dataset import action_chunks, first_frame_key, key_str, key_tuple
from vitacbullet.errors import VitacError
from vitacbullet.schema import action_reference_index


def sine_pos_2d(h: int, w: int, d: int, temperature: float = 10000.0) -> torch.Tensor:
    """DETR's normalized sine embedding of an h×w grid -> (h·w, d): first half y, second half x."""
    npf = d // 2
    y = torch.arange(1, h + 1, dtype=torch.float32)[:, None].expand(h, w) / h * 2 * math.pi
    x = torch.arange(1, w + 1, dtype=torch.float32)[None, :].expand(h, w) / w * 2 * math.pi
    dim_t = temperature ** (2 * (torch.arange(npf) // 2) / npf)
    px, py = x[..., None] / dim_t, y[..., None] / dim_t
    px = torch.stack([px[..., 0::2].sin(), px[..., 1::2].cos()], -1).flatten(-2)
    py = torch.stack([py[..., 0::2].sin(), py[..., 1::2].cos()], -1).flatten(-2)
    return torch.cat([py, px], -1).reshape(h * w, d)


def sine_pos_1d(n: int, d: int) -> torch.Tensor:
    pos = torch.arange(n, dtype=torch.float32)[:, None]
    div = torch.exp(torch.arange(0, d, 2, dtype=torch.float32) * (-math.log(10000.0) / d))
    pe = torch.zeros(n, d)
    pe[:, 0::2], pe[:, 1::2] = torch.sin(pos * div), torch.cos(pos * div)[:, : d // 2]
    return pe


class DecoderLayer(nn.Module):
    """DETR/ACT decoder layer (post-norm): self-attention over queries, cross-attention to memory, FFN."""

    def __init__(self, d, heads, ffn, dropout):
        super().__init__()
        self.self_attn = nn.MultiheadAttention(d, heads, dropout=dropout, batch_first=True)
        self.cross_attn = nn.MultiheadAttention(d, heads, dropout=dropout, batch_first=True)
        self.ffn = ffn_block(d, ffn, dropout)
        self.norms = nn.ModuleList(nn.LayerNorm(d) for _ in range(3))
        self.drops = nn.ModuleList(Dropout(dropout) for _ in range(3))

    def forward(self, tgt, query_pos, memory, mem_pos):
        q = tgt + query_pos
        tgt = self.norms[0](tgt + self.drops[0](self.self_attn(q, q, tgt, need_weights=False)[0]))
        a = self.cross_attn(tgt + query_pos, memory + mem_pos, memory, need_weights=False)[0]
        tgt = self.norms[1](tgt + self.drops[1](a))
        return self.norms[2](tgt + self.drops[2](self.ffn(tgt)))


def camera_group(cfg: ACTConfig) -> dict:
    """Every camera's tokens, side by side, through one ResNet."""
    return dict(name="cameras", modality="I", kind="rgb", backbone="vision", keys=[("pixels", c) for c in cfg.cameras],
                hw=cfg.camera_hw)


def repr_groups(cfg: ACTConfig) -> dict:
    """The token group of each tactile representation: (name, modality, input kind, backbone id, keys)."""
    return {
        "raw": dict(name="tactile", modality="T", kind="rgb", backbone="tactile", keys=[("tactile", p) for p in cfg.pads]),
        "tmc": dict(name="tmc", modality="Corr", kind="tmc", backbone="corr", keys=[("tmc", p) for p in cfg.pads],
                    hw=cfg.corr_hw),
        "cumulative": dict(name="flow", modality="Corr", kind="flow", backbone="corr",
                           keys=[("flow", p, "cumulative") for p in cfg.pads], hw=cfg.corr_hw),
    }


IN_CHANNELS = {"rgb": 3, "tmc": 1, "flow": 2}
MODALITY_ORDER = ("p", "I", "T", "Corr")
TOUCH_MODALITIES = ("T", "Corr")  # the groups that get magnitude features (cameras keep scale invariance)
TOUCH_BACKBONES = ("tactile", "corr")  # the ResNets touch_norm applies to (ACT + T's tactile uses "vision")


@register_policy("act", "act_t", "tactile_act")
class ACTPolicy(ChunkPolicy, Policy):
    config_class = ACTConfig

    def __init__(self, cfg: ACTConfig, train: dict | None = None, obs_shapes: dict | None = None,
                 task: str | None = None):
        super().__init__()
        cfg = cfg.validate()
        self.cfg = cfg
        self.name = cfg.policy
        d = cfg.hidden
        self.groups = self.token_groups(cfg)
        for x in self.groups:
            x.setdefault("hw", cfg.tactile_hw)
            x.setdefault("pooled", False)
        self.backbones = nn.ModuleDict()
        for g in self.groups:
            if g["backbone"] not in self.backbones:
                # the scalar TMC / 2-channel flow maps carry far less than RGB: a narrower ResNet can suffice
                width = cfg.corr_resnet_width if g["backbone"] == "corr" and cfg.corr_resnet_width else cfg.resnet_width
                touch = g["backbone"] in TOUCH_BACKBONES and cfg.backbone_norm != "batch"
                self.backbones[g["backbone"]] = ResNet18(IN_CHANNELS[g["kind"]], width,
                                                         cfg.touch_norm if touch else cfg.backbone_norm)
        c_feat = cfg.resnet_width * 8
        self.token_proj = nn.ModuleDict({g["name"]: nn.Conv2d(self.backbones[g["backbone"]].out_channels, d, 1)
                                         for g in self.groups if not g["pooled"]})
        # touch groups get magnitude features (width d) per pad; a pooled group's go into the state input
        mag_groups = [g for g in self.groups if cfg.touch_magnitude and g["modality"] in TOUCH_MODALITIES]
        n_pooled = sum(len(g["keys"]) for g in self.groups if g["pooled"])
        n_pooled_mag = sum(len(g["keys"]) for g in mag_groups if g["pooled"])
        p = cfg.proprio_dim
        self.state_proj = self.make_state_proj(p + n_pooled * c_feat + n_pooled_mag * d, d)
        self.latent_proj = nn.Linear(cfg.latent_dim, d)
        self.state_pos = nn.Parameter(torch.randn(2, d) * 0.02)  # ACT's additional_pos_embed for [z, proprio]
        n_tok_groups = sum(not g["pooled"] for g in self.groups)
        self.group_embed = nn.Parameter(torch.zeros(n_tok_groups, d))  # tells apart groups with equal sine grids
        self.modalities = [m for m in MODALITY_ORDER if m == "p" or any(
            g["modality"] == m and not g["pooled"] for g in self.groups)]
        self.encoder = self.make_encoder(cfg, len(self.modalities))
        # CVAE encoder over [CLS, proprio, a_1..a_K]
        self.vae_cls = nn.Parameter(torch.randn(1, 1, d) * 0.02)
        self.vae_proprio = nn.Linear(p, d)
        self.vae_action = nn.Linear(cfg.action_dim, d)
        self.vae_encoder = detr_encoder(cfg.vae_enc_layers, d, cfg.heads, cfg.ffn, cfg.dropout)
        self.vae_out = nn.Linear(d, 2 * cfg.latent_dim)
        self.register_buffer("vae_pos", sine_pos_1d(cfg.chunk_size + 2, d)[None], persistent=False)
        self.decoder = nn.ModuleList(DecoderLayer(d, cfg.heads, cfg.ffn, cfg.dropout) for _ in range(cfg.dec_layers))
        self.decoder_norm = nn.LayerNorm(d)
        self.query_pos = nn.Parameter(torch.randn(cfg.chunk_size, d) * 0.02)
        self.action_head = nn.Linear(d, cfg.action_dim)
        self.proprio_norm = Normalizer(p, "mean_std")
        # relative actions: statistics per (chunk step, dim), since the offset grows along the chunk
        self.relative = cfg.action_frame == "relative"
        self.action_norm = Normalizer(cfg.action_dim * (cfg.chunk_size if self.relative else 1), "mean_std")
        self.register_buffer("action_ref", torch.tensor(action_reference_index(cfg.action_dim)) if self.relative
                             else torch.zeros(0, dtype=torch.long), persistent=False)
        self.register_buffer("tmc_scale", torch.ones(1))  # fitted: std of TMC over training frames
        self.register_buffer("flow_scale", torch.ones(1))
        # built last, so every other weight draws the same random numbers with touch_magnitude on or off
        self.magnitude = nn.ModuleDict({g["name"]: TouchMagnitude(IN_CHANNELS[g["kind"]], g["kind"], d)
                                        for g in mag_groups})
        obs_keys = ["proprio"] + [key_str(k) for g in self.groups for k in g["keys"]]
        # raw tactile images enter as differences from their reference frame (tactile_ref="first")
        self.ref_keys = sorted({k for g in self.groups if g["keys"][0][0] == "tactile" for k in g["keys"]}
                               if cfg.tactile_ref == "first" else [])
        self.config = self.config_layout(
            cfg, train, obs_shapes, task, obs_keys, cfg.chunk_size, executor=cfg.executor,
            n_action_steps=cfg.n_action_steps, ensemble_coeff=cfg.ensemble_coeff,
            ensemble_scale=cfg.ensemble_scale,
            ref_keys=[key_str(k) for k in self.ref_keys], modalities=self.modalities,
            token_groups=[g["name"] for g in self.groups])

    # ---- what ViTacMotor changes (algorithms/vitacmotor/modeling_vitacmotor.py) ----------------
    def token_groups(self, cfg: ACTConfig) -> list[dict]:
        """Modality groups in token order after [z, proprio]: the cameras, then the baseline's tactile input."""
        g = [camera_group(cfg)]
        if cfg.policy in ("act_t", "tactile_act") and not cfg.pads:
            raise VitacError(f"{cfg.policy} needs ('tactile', pad) images; the dataset has none")
        if cfg.pads and cfg.policy == "act_t":
            g.append(dict(name="tactile", modality="T", kind="rgb", backbone="vision",
                          keys=[("tactile", p) for p in cfg.pads], pooled=True))
        elif cfg.pads and cfg.policy == "tactile_act":
            g.append(repr_groups(cfg)["raw"])
        elif cfg.pads and cfg.tactile_repr != "none":
            g.append(repr_groups(cfg)[cfg.tactile_repr])
        return g

    def make_state_proj(self, n_in: int, d: int) -> nn.Module:
        """ACT's linear proprio token; ACT+T concatenates pooled tactile features into its input."""
        return nn.Linear(n_in, d)

    def make_encoder(self, cfg: ACTConfig, n_modalities: int) -> nn.Module:
        """The transformer encoder over all tokens: ACT's DETR post-norm stack."""
        return detr_encoder(cfg.enc_layers, cfg.hidden, cfg.heads, cfg.ffn, cfg.dropout)

    def segments(self, segments: list, sizes: dict, total: int) -> list:
        """The encoder's token segments, one per modality (what MoT routes by)."""
        return segments

    @torch.no_grad()
    def fit_stats(self, td: TensorDict, max_frames: int = 2000) -> dict:
        """Normalization statistics from the TRAINING frames (stored as buffers); returns a summary."""
        self.proprio_norm.fit(td["proprio"].clone())
        if self.relative:
            chunk, _ = action_chunks(td["action"].clone(), td["episode"].clone(), self.cfg.chunk_size)
            self.action_norm.fit(self._offset(chunk, td["proprio"].clone()).flatten(1))
        else:
            self.action_norm.fit(td["action"].clone())
        n = td.batch_size[0]
        idx = subsample(n, max_frames)
        for kind, buf in (("tmc", self.tmc_scale), ("flow", self.flow_scale)):
            keys = [k for g in self.groups if g["kind"] == kind for k in g["keys"]]
            if keys:
                vals = torch.cat([td.get(k)[idx].float().flatten() for k in keys])
                buf.fill_(float(vals.std().clamp_min(1e-6)))
        summary = {"proprio": {"mean": self.proprio_norm.shift.tolist(), "std": self.proprio_norm.scale.tolist()},
                   "action": {"mean": self.action_norm.shift.tolist(), "std": self.action_norm.scale.tolist()},
                   "tmc_scale": float(self.tmc_scale), "flow_scale": float(self.flow_scale), "frames": n}
        self.config["normalization"] = summary
        return summary

    # ---- model -------------------------------------------------------------------------------
    def _image(self, x: torch.Tensor, kind: str, hw) -> torch.Tensor:
        if kind == "rgb":  # uint8 (B, H, W, 3)
            return rgb_image(x, tuple(hw))
        elif kind == "tmc":  # (B, h, w) or (B, 1, h, w)
            x = (x.float() if x.dim() == 4 else x.float()[:, None]) / self.tmc_scale
        else:  # flow (B, h, w, 2)
            x = x.permute(0, 3, 1, 2).float() / self.flow_scale
        return resize(x, tuple(hw))

    def _backbone_input(self, obs: TensorDict, g: dict, k) -> torch.Tensor:
        """What group ``g``'s backbone sees for key ``k``: the image, minus its reference frame for ref keys."""
        x = self._image(obs.get(k), g["kind"], g["hw"])
        if k in self.ref_keys:
            x = x - self._image(obs.get(first_frame_key(k)), g["kind"], g["hw"])
        return x

    def encode_group(self, g: dict, imgs: torch.Tensor, bsz: int) -> torch.Tensor:
        """Group ``g``'s output from its backbone input ``imgs`` (n·B, C, h, w), one block of B per key:
        a token map (B, d, h, n·w), or for a pooled group its features (B, n·(C_feat [+ d])).

        A touch group's magnitude features (per pad) are added to every token of that pad, or
        concatenated to the pad's pooled feature.
        """
        feat = self.backbones[g["backbone"]](imgs)  # (n·B, C, h, w)
        n = len(g["keys"])
        mag = self.magnitude[g["name"]](imgs).view(n, bsz, -1) if g["name"] in self.magnitude else None
        if g["pooled"]:
            pooled = feat.mean((2, 3)).view(n, bsz, -1)
            if mag is not None:
                pooled = torch.cat([pooled, mag], -1)
            return pooled.permute(1, 0, 2).reshape(bsz, -1)
        f = self.token_proj[g["name"]](feat)
        _, d, h, w = f.shape
        f = f.view(n, bsz, d, h, w)
        if mag is not None:
            f = f + mag[..., None, None]
        # cameras side by side along width, as ACT concatenates them, so each camera gets its own x range
        return f.permute(1, 2, 3, 0, 4).reshape(bsz, d, h, n * w)

    def _tokens(self, obs: TensorDict, z: torch.Tensor):
        """Encoder input tokens (B, S, d), positions (1, S, d), modality segments, pooled features."""
        bsz = z.shape[0]
        toks, poss, mods, pooled = [], [], [], []
        gi = 0
        for g in self.groups:
            imgs = torch.cat([self._backbone_input(obs, g, k) for k in g["keys"]], 0)
            f = self.encode_group(g, imgs, bsz)
            if g["pooled"]:
                pooled.append(f)
                continue
            _, d, h, w = f.shape
            toks.append(f.flatten(2).transpose(1, 2))
            poss.append(sine_pos_2d(h, w, d).to(f) + self.group_embed[gi])
            mods.append((g["modality"], h * w))
            gi += 1
        prop = self.proprio_norm(obs.get("proprio").float())
        state_in = torch.cat([prop, *pooled], -1) if pooled else prop
        state = torch.stack([self.latent_proj(z), self.state_proj(state_in)], 1)
        x = torch.cat([state, *toks], 1)
        pos = torch.cat([self.state_pos, *poss], 0)[None]
        # contiguous segment per modality, in MODALITY_ORDER (groups are already in that order)
        sizes = {"p": 2}
        for m, s in mods:
            sizes[m] = sizes.get(m, 0) + s
        segments, start = [], 0
        for m in self.modalities:
            segments.append((start, start + sizes[m]))
            start += sizes[m]
        return x, pos, self.segments(segments, sizes, start)

    def _encode_latent(self, prop_n, actions_n, is_pad):
        bsz = prop_n.shape[0]
        x = torch.cat([self.vae_cls.expand(bsz, -1, -1), self.vae_proprio(prop_n)[:, None],
                       self.vae_action(actions_n)], 1)
        mask = torch.cat([torch.zeros(bsz, 2, dtype=torch.bool, device=x.device), is_pad], 1)
        h = self.vae_encoder(x, self.vae_pos, key_padding_mask=mask)
        mu, logvar = self.vae_out(h[:, 0]).chunk(2, -1)
        return mu, logvar

    def forward(self, obs: TensorDict, actions_n=None, is_pad=None):
        """Normalized action chunk (B, K, A), and (mu, logvar) when training targets are given."""
        bsz = obs.batch_size[0]
        mu = logvar = None
        if actions_n is not None:
            mu, logvar = self._encode_latent(self.proprio_norm(obs.get("proprio").float()), actions_n, is_pad)
            z = mu + torch.exp(0.5 * logvar) * torch.randn_like(mu) if self.training else mu
        else:
            z = torch.zeros(bsz, self.cfg.latent_dim, device=self.query_pos.device)
        x, pos, segments = self._tokens(obs, z)
        memory = self.encoder(x, pos, segments)
        tgt = torch.zeros(bsz, self.cfg.chunk_size, self.cfg.hidden, device=x.device)
        qpos = self.query_pos[None]
        layers = self.decoder[:1] if self.cfg.decoder_semantics == "first_layer_only" else self.decoder
        for layer in layers:
            tgt = layer(tgt, qpos, memory, pos)
        return self.action_head(self.decoder_norm(tgt)), mu, logvar

    # ---- action frames: absolute joint targets, or offsets from the current joints (per chunk step) ----
    def _reference(self, proprio: torch.Tensor) -> torch.Tensor:
        """(B, 1, A): the current joints/gripper each action dim is relative to."""
        return proprio.float()[:, self.action_ref][:, None]

    def _offset(self, chunk: torch.Tensor, proprio: torch.Tensor) -> torch.Tensor:
        return chunk.float() - self._reference(proprio)

    def normalize_chunk(self, chunk: torch.Tensor, proprio: torch.Tensor) -> torch.Tensor:
        """Env-unit chunk (B, K, A) -> the normalized regression target."""
        if not self.relative:
            return self.action_norm(chunk.float())
        return self.action_norm(self._offset(chunk, proprio).flatten(1)).view(chunk.shape)

    def unnormalize_chunk(self, pred: torch.Tensor, proprio: torch.Tensor) -> torch.Tensor:
        """Normalized prediction (B, K, A) -> env-unit chunk."""
        if not self.relative:
            return self.action_norm.inverse(pred)
        return self.action_norm.inverse(pred.flatten(1)).view(pred.shape) + self._reference(proprio)

    def loss(self, batch: TensorDict) -> TensorDict:
        target = self.normalize_chunk(batch["action_chunk"], batch["proprio"])
        is_pad = batch["action_is_pad"]
        pred, mu, logvar = self(batch, target, is_pad)
        valid = (~is_pad).unsqueeze(-1).to(pred.dtype)
        l1 = ((pred - target).abs() * valid).sum() / (valid.sum() * pred.shape[-1]).clamp_min(1)
        kl = (-0.5 * (1 + logvar - mu.pow(2) - logvar.exp())).sum(-1).mean()
        return TensorDict({"loss_l1": l1, "loss_kl": self.cfg.beta * kl, "kl": kl.detach()}, [])

    @torch.no_grad()
    def predict_chunk(self, obs: TensorDict) -> torch.Tensor:
        """Action chunk (B, K, A) in env units with z = 0."""
        dev = self.query_pos.device
        keys = [key_tuple(k) for k in self.config["obs_keys"]] + [first_frame_key(k) for k in self.ref_keys]
        obs = obs.select(*keys).to(dev)
        pred, _, _ = self(obs)
        return self.unnormalize_chunk(pred, obs.get("proprio")).cpu()

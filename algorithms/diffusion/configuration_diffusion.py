"""Configuration of Diffusion Policy (``dp``) and Policy Consensus (``policy_consensus``).

Defaults follow real-stanford/diffusion_policy (see /work/shared/notes/policies.md): observation
horizon 2, prediction horizon 16, 8 executed actions, DDPM with 100 ``squaredcos_cap_v2`` steps,
ε-prediction clipped to ±1, DDIM with 10 steps at inference, EMA (power 0.75, max 0.9999),
GroupNorm ResNet-18 + spatial-softmax keypoints per camera, min–max normalization to [−1, 1],
AdamW lr 1e-4 (betas 0.95/0.999, weight decay 1e-6), cosine schedule with 500 warm-up steps.

Training hyperparameters live in the policy's ``config["train"]`` (algorithms/presets.py TRAIN_PRESETS
updated with ``TRAIN_OVERRIDES`` below); this dataclass is the architecture only.

Presets:
- ``tiny``: seconds; tests only.
- ``cpu``: U-Net 32/64/128 (Policy Consensus: 32/64 per expert and one encoder for both pads, see ``_CONSENSUS_PRESETS``), ResNet-18
  width 16 on 72×72 crops of 80×80; 9000 steps of batch 32 (Policy Consensus: 4000) in under 30 min on
  2 cores, one DDIM-10 chunk in tens of ms on one core.
- ``paper``: the reference's sizes (U-Net down_dims 256/512/1024, full-width ResNet-18) for a GPU.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

from vitacbullet.errors import VitacError, check_choice
from vitacbullet.schema import CAMERAS, PADS, TACTILE_REPRS

PRESETS = ("tiny", "cpu", "paper")


@dataclass
class DiffusionConfig:
    preset: str = "cpu"
    # --- observations -------------------------------------------------------------------
    cameras: tuple = CAMERAS
    tactile_repr: str = "none"  # raw | cumulative | tmc | none (DP* is vision-only)
    pads: tuple = PADS
    use_proprio: bool = True
    image_size: int = 80  # camera images are resized to this square, then cropped
    crop_size: int = 72  # random crop at training, center crop at inference (0 = no crop)
    tactile_size: tuple = (64, 80)  # (h, w) tactile maps are resized to (no crop: position matters)
    encoder_width: int = 16  # ResNet-18 stage-1 width (64 = the standard network)
    # One encoder for both tactile pads (they are the same sensor, mirrored) instead of one per pad.
    share_pad_encoder: bool = False
    num_keypoints: int = 16  # spatial-softmax keypoints per image
    feature_dim: int = 64  # per-image feature after the keypoint projection
    # --- horizons -----------------------------------------------------------------------
    n_obs_steps: int = 2
    horizon: int = 16
    n_action_steps: int = 8
    # --- U-Net --------------------------------------------------------------------------
    down_dims: tuple = (32, 64, 128)  # cpu: 1.5 M U-Net weights; one denoising call is memory-bound at batch 1
    step_embed_dim: int = 32
    kernel_size: int = 5
    n_groups: int = 8
    # --- diffusion ----------------------------------------------------------------------
    num_train_steps: int = 100
    beta_schedule: str = "squaredcos_cap_v2"
    prediction: str = "epsilon"
    clip_sample: bool = True
    clip_range: float = 1.0
    sampler: str = "ddim"  # inference sampler: ddim | ddpm
    num_inference_steps: int = 10
    ddim_eta: float = 0.0
    # Padded chunk entries (past the episode end) are filled with the last valid action, as the
    # reference's sequence sampler does; True also drops them from the loss.
    mask_padding: bool = False
    # --- EMA ----------------------------------------------------------------------------
    use_ema: bool = True
    ema_power: float = 0.75
    ema_inv_gamma: float = 1.0
    ema_max_decay: float = 0.9999
    ema_update_after_step: int = 0
    seed: int = 0  # seed of the inference-noise generator (same seed, same actions)
    # --- filled from the dataset --------------------------------------------------------
    proprio_dim: int = 0
    action_dim: int = 0

    @property
    def use_vision(self) -> bool:
        return len(self.cameras) > 0

    @property
    def use_tactile(self) -> bool:
        return self.tactile_repr != "none"

    def validate(self) -> "DiffusionConfig":
        check_choice("preset", self.preset, PRESETS)
        check_choice("tactile_repr", self.tactile_repr, TACTILE_REPRS)
        check_choice("sampler", self.sampler, ("ddim", "ddpm"))
        for cam in self.cameras:
            if not isinstance(cam, str):
                raise VitacError(f"cameras must be names like 'third', got {cam!r}")
        if not (self.use_vision or self.use_tactile or self.use_proprio):
            raise VitacError("the policy has no input: enable cameras, a tactile_repr or use_proprio")
        if self.n_obs_steps < 1:
            raise VitacError(f"n_obs_steps must be >= 1, got {self.n_obs_steps}")
        if not 1 <= self.n_action_steps <= self.horizon:
            raise VitacError(f"n_action_steps must be in 1..horizon={self.horizon}, got {self.n_action_steps}")
        n_down = len(self.down_dims) - 1
        if self.horizon % (2 ** n_down):
            raise VitacError(f"horizon {self.horizon} must be divisible by 2^{n_down} for down_dims "
                             f"{tuple(self.down_dims)}; choose a multiple of {2 ** n_down}")
        if self.crop_size > self.image_size:
            raise VitacError(f"crop_size {self.crop_size} exceeds image_size {self.image_size}; lower it or set 0")
        return self

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        return {k: list(v) if isinstance(v, tuple) else v for k, v in d.items()}

    @classmethod
    def from_dict(cls, d: dict) -> "DiffusionConfig":
        names = {f.name: f for f in dataclasses.fields(cls)}
        unknown = sorted(set(d) - set(names))
        if unknown:
            raise VitacError(f"unknown {cls.__name__} fields {unknown}; this checkpoint was written by another "
                             "version, or the option is misspelled")
        kw = {}
        for k, v in d.items():
            default = names[k].default if names[k].default is not dataclasses.MISSING else None
            kw[k] = tuple(v) if isinstance(v, list) and isinstance(default, tuple) else v
        return cls(**kw).validate()

    @classmethod
    def from_preset(cls, preset: str = "cpu", **overrides) -> "DiffusionConfig":
        check_choice("preset", preset, PRESETS)
        base = dict(_PRESETS[preset])
        base.update(overrides)
        return cls.from_dict({"preset": preset, **base})


_PRESETS = {
    "tiny": dict(image_size=32, crop_size=28, tactile_size=(24, 32), encoder_width=8, num_keypoints=8,
                 feature_dim=16, down_dims=(32, 64), step_embed_dim=32),
    "cpu": dict(),
    "paper": dict(image_size=128, crop_size=116, tactile_size=(120, 160), encoder_width=64, num_keypoints=32,
                  feature_dim=64, down_dims=(256, 512, 1024), step_embed_dim=128),
}

# Training-loop entries that differ from algorithms/presets.py TRAIN_PRESETS for the diffusion family
# (the reference: AdamW lr 1e-4, betas 0.95/0.999, weight decay 1e-6, 500 warm-up steps, batch 64).
TRAIN_OVERRIDES = {
    "tiny": dict(),
    # cpu: 9000 steps of batch 32 took 28.1 min on 2 idle cores (session 6). At 4000 steps (11.8 min)
    # DP grasped the eraser in 0 of 15 whiteboard episodes, at 9000 in 12 of 15 (README, session 6).
    "cpu": dict(lr=3e-4, weight_decay=1e-6, batch_size=32, steps=9000, warmup_steps=200),
    "paper": dict(lr=1e-4, weight_decay=1e-6, batch_size=64, steps=100_000, warmup_steps=500),
}
# Policy Consensus trains two experts per step (~1.8x DP's step time), so 9000 steps would take about
# 47 min here; it keeps 4000 (20.8 min, session 5) until a longer run is measured.
CONSENSUS_TRAIN_OVERRIDES = {"cpu": dict(steps=4000)}
ADAM_BETAS = (0.95, 0.999)

# Policy Consensus runs one U-Net per expert at every denoising step. On one core a cpu-preset U-Net
# call is dispatch-bound (~80 small ops), so two 3-level U-Nets cost twice DP's chunk time; running
# them as one grouped pass was slower still (grouped conv1d is not faster than two ungrouped ones
# at this size). Two levels per expert brought a DDIM-10 chunk from ~91 ms to ~52–63 ms on one core
# (bench, session 4). The touch expert's two pads share one encoder and go through it as one batch
# (a ResNet call at batch 4 costs about what it costs at 2): about 5 % off a chunk in one interleaved
# A/B run; 46.8–50.9 ms in three bench runs of session 5, 45.1–46.3 ms in three of session 6 (README).
_CONSENSUS_PRESETS = {"cpu": dict(down_dims=(32, 64), share_pad_encoder=True)}


@dataclass
class ConsensusConfig(DiffusionConfig):
    """Policy Consensus: one diffusion expert per modality, mixed by a router (or fixed weights)."""

    tactile_repr: str = "raw"
    experts: tuple = ("vision", "touch")  # modalities; each expert also sees proprio
    router_hidden: int = 128
    # Fixed-weight composition of separately trained ``dp`` experts: their configs and the weights.
    # When set, there is no router and ``experts`` is ignored.
    expert_configs: list = field(default_factory=list)
    fixed_weights: list = field(default_factory=list)

    @classmethod
    def from_preset(cls, preset: str = "cpu", **overrides) -> "ConsensusConfig":
        return super().from_preset(preset, **{**_CONSENSUS_PRESETS.get(preset, {}), **overrides})

    def validate(self) -> "ConsensusConfig":
        super().validate()
        if self.expert_configs:
            if len(self.fixed_weights) != len(self.expert_configs):
                raise VitacError(f"{len(self.expert_configs)} experts but {len(self.fixed_weights)} fixed weights; "
                                 "give one weight per expert")
            return self
        for m in self.experts:
            check_choice("consensus expert", m, ("vision", "touch"))
        if "vision" in self.experts and not self.use_vision:
            raise VitacError("the vision expert needs cameras; set cameras or drop 'vision' from experts")
        if "touch" in self.experts and not self.use_tactile:
            raise VitacError("the touch expert needs tactile input; set tactile_repr to raw, cumulative or tmc")
        if len(self.experts) < 1:
            raise VitacError("policy_consensus needs at least one expert")
        return self


def make_config(cls, name: str, preset: str, info: dict, options: dict):
    """(model config, training overrides) from a dataset's ``info`` and the user's ``options``.

    ``options``: ``tactile_repr``, any field of ``cls`` (e.g. ``horizon``, ``cameras``) or any
    training-preset key (e.g. ``lr``); anything else is a VitacError naming the allowed keys.
    """
    from vitacbullet.training.presets import TRAIN_PRESETS

    check_choice("preset", preset, PRESETS)
    shapes = info["shapes"]
    names = {f.name for f in dataclasses.fields(cls)} - {"preset", "proprio_dim", "action_dim", "expert_configs",
                                                        "fixed_weights"}
    model, train = {}, {}
    for k, v in dict(options or {}).items():
        if k in names:
            model[k] = v
        elif k in TRAIN_PRESETS[preset]:
            train[k] = v
        else:
            raise VitacError(f"unknown option {k!r} for {name}; choose from: "
                             f"{', '.join(sorted(names | set(TRAIN_PRESETS[preset])))}")
    model.setdefault("cameras", [c for c in CAMERAS if f"pixels/{c}" in shapes])
    model.setdefault("pads", [p for p in PADS if f"tactile/{p}" in shapes or f"tmc/{p}" in shapes])
    missing = [c for c in model["cameras"] if f"pixels/{c}" not in shapes]
    if missing:
        raise VitacError(f"cameras {missing} are not in the dataset (it has: {sorted(shapes)}); pick from its cameras")
    cfg = cls.from_preset(preset, proprio_dim=int(info["proprio_dim"]), action_dim=int(info["action_dim"]), **model)
    consensus = CONSENSUS_TRAIN_OVERRIDES.get(preset, {}) if name == "policy_consensus" else {}
    return cfg, {**TRAIN_PRESETS[preset], **TRAIN_OVERRIDES[preset], **consensus, **train}

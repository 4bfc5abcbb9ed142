"""Configuration of Diffusion Policy (``dp``); Policy Consensus builds on it (algorithms/consensus/).

Defaults follow real-stanford/diffusion_policy (see /work/shared/notes/policies.md): observation
horizon 2, prediction horizon 16, 8 executed actions, DDPM with 100 ``squaredcos_cap_v2`` steps,
ε-prediction clipped to ±1, DDIM with 10 steps at inference, EMA (power 0.75, max 0.9999),
GroupNorm ResNet-18 + spatial-softmax keypoints per camera (tactile pads: plus their magnitude
features, ``touch_magnitude``, which the reference lacks), min–max normalization to [−1, 1],
AdamW lr 1e-4 (betas 0.95/0.999, weight decay 1e-6), cosine schedule with 500 warm-up steps.

Training hyperparameters live in the policy's ``config["train"]`` (the loop's TRAIN_PRESETS updated
with the ``"train"`` entries of ``DP_PRESETS`` below); this dataclass is the architecture only.

Presets:
- ``tiny``: seconds; tests only.
- ``cpu``: U-Net 32/64/128, ResNet-18 width 16 on 72×72 crops of 80×80; 9000 steps of batch 32 in
  under 30 min on 2 cores, one DDIM-10 chunk in tens of ms on one core.
- ``paper``: the reference's sizes (U-Net down_dims 256/512/1024, full-width ResNet-18) for a GPU.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

from vitacbullet.algorithms.common.base import PolicyConfig, check_bool
from vitacbullet.algorithms.common.encoders import NORMS
from vitacbullet.errors import VitacError, check_choice
from vitacbullet.schema import CAMERAS, PADS, TACTILE_REPRS

# The family's presets: architecture ("model") and the training-loop entries that differ from the loop's
# TRAIN_PRESETS ("train"; the reference: AdamW lr 1e-4, betas 0.95/0.999, weight decay 1e-6, 500 warm-up
# steps, batch 64).
DP_PRESETS = {
    "tiny": {"model": dict(image_size=32, crop_size=28, tactile_size=(24, 32), encoder_width=8, num_keypoints=8,
                           feature_dim=16, down_dims=(32, 64), step_embed_dim=32),
             "train": dict()},
    # cpu: at 4000 steps DP grasped the eraser in none of 15 whiteboard episodes, at 9000 in 12 of 15.
    "cpu": {"model": dict(),
            "train": dict(lr=3e-4, weight_decay=1e-6, batch_size=32, steps=9000, warmup_steps=200)},
    "paper": {"model": dict(image_size=128, crop_size=116, tactile_size=(120, 160), encoder_width=64, num_keypoints=32,
                            feature_dim=64, down_dims=(256, 512, 1024), step_embed_dim=128),
              "train": dict(lr=1e-4, weight_decay=1e-6, batch_size=64, steps=100_000, warmup_steps=500)},
}
ADAM_BETAS = (0.95, 0.999)


@dataclass
class DiffusionConfig(PolicyConfig):
    presets: ClassVar[dict] = DP_PRESETS
    legacy_defaults: ClassVar[dict] = {"touch_magnitude": False}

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
    # Log-scale magnitude features of each pad's input concatenated to its keypoints: the GroupNorm ResNet
    # and the keypoints are blind to input scale (algorithms/common/magnitude.py). False rebuilds the
    # networks of before (same weights and outputs for the same seed).
    touch_magnitude: bool = True
    touch_norm: str = "group"  # norm of the tactile encoders' ResNets (the cameras' stay GroupNorm)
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
        super().validate()
        check_choice("tactile_repr", self.tactile_repr, TACTILE_REPRS)
        check_choice("sampler", self.sampler, ("ddim", "ddpm"))
        check_choice("touch_norm", self.touch_norm, NORMS)
        check_bool("touch_magnitude", self.touch_magnitude)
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

    @classmethod
    def dataset_fields(cls, name: str, info: dict, model: dict) -> dict:
        shapes = info["shapes"]
        cameras = model.get("cameras", [c for c in CAMERAS if f"pixels/{c}" in shapes])
        missing = [c for c in cameras if f"pixels/{c}" not in shapes]
        if missing:
            raise VitacError(f"cameras {missing} are not in the dataset (it has: {sorted(shapes)}); pick from its cameras")
        pads = model.get("pads", [p for p in PADS if f"tactile/{p}" in shapes or f"tmc/{p}" in shapes])
        return {**super().dataset_fields(name, info, model), "cameras": cameras, "pads": pads}

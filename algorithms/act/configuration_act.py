"""Configuration of the ACT family (ACT*, ACT+T, TactileACT, ViTacMotor) and its ablations.

Architecture per policy (what the options select; see README notes):

| policy        | tokens in the transformer encoder                         | encoder           |
|---------------|-----------------------------------------------------------|-------------------|
| act           | [z, proprio] + camera tokens (+ one tactile repr, own ResNet, if tactile_repr≠none) | DETR post-norm |
| act_t         | [z, proprio ‖ pooled tactile features] + camera tokens; tactile through the camera ResNet | DETR post-norm |
| tactile_act   | [z, proprio] + camera tokens + tactile tokens (own ResNet) | DETR post-norm   |
| vitacmotor    | p=[z, proprio MLP], I=cameras, T=tactile, Corr=TMC (own ResNets) | fusion=mot/concat/cross_attn (paper residual form) |

``tactile_repr`` for ``act`` (Table 3): none | raw (tactile RGB) | cumulative (("flow",pad,"cumulative"), 2 ch) |
tmc (1 ch); ``act`` with raw builds the same token groups, and so the same network, as ``tactile_act``
(Table 3's "ACT + raw" row repeats TactileACT's cell exactly: README, session 11).
For ``vitacmotor`` (Table 2): tmc (T + Corr, default) | raw (T only) | cumulative (T + cumulative flow as
the Corr modality) | none (vision + proprio only). Table 2: Base = raw+concat, +TMC = tmc+concat,
+MoT = raw+mot, full = tmc+mot. Table 4: concat / cross_attn / mot, all with tmc.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, field, fields

from vitacbullet.errors import VitacError, check_choice
from vitacbullet.schema import FUSIONS, TACTILE_REPRS

ACT_FAMILY = ("act", "act_t", "tactile_act", "vitacmotor")
ENSEMBLE_COEFF = 0.01  # ACT's temporal-ensemble coefficient: nearly a plain mean over the stored chunks

# decoder_semantics: "all_layers" feeds every decoder layer in sequence (the fix); "first_layer_only"
# reproduces the original ACT code, which read the first layer's output (act#10/#25/#52).
DECODER_SEMANTICS = ("all_layers", "first_layer_only")
# action_frame: "absolute" regresses the joint targets themselves (ACT); "relative" regresses each chunk
# entry minus the current joint/gripper proprio, normalized per chunk step. Absolute targets spread
# over the whole workspace (std up to 0.29 rad on the whiteboard demos), so a small normalized error is
# millimetres at the tool; the next step's offset from the current joints has std 0.010–0.013 rad.
ACTION_FRAMES = ("absolute", "relative")
# tactile_ref: "first" feeds raw tactile images as differences from the episode's first frame (the gel
# before contact), as GelSight-style pipelines do. Why: each episode draws a new random marker pattern
# (sensor randomization), so a raw image is mostly that episode's texture; a from-scratch ResNet learns
# to ignore it and its output goes constant (README, "touch probes"). The difference keeps what contact
# changed: marker motion and shading. "none" is the paper's raw image.
TACTILE_REFS = ("none", "first")


@dataclass
class ACTConfig:
    policy: str = "act"
    preset: str = "cpu"
    tactile_repr: str = "none"
    fusion: str = "none"
    hidden: int = 128
    ffn: int = 512
    heads: int = 4
    enc_layers: int = 2
    dec_layers: int = 3
    vae_enc_layers: int = 2
    latent_dim: int = 32
    chunk_size: int = 25
    beta: float = 10.0
    dropout: float = 0.1
    camera_hw: tuple = (64, 64)
    tactile_hw: tuple = (48, 64)
    corr_hw: tuple = (36, 48)  # TMC / flow maps: smooth (DIS works on patches), so encoded smaller than tactile RGB
    resnet_width: int = 16
    corr_resnet_width: int = 0  # ResNet width for the 1-2 channel TMC/flow maps (0 = resnet_width)
    backbone_norm: str = "group"  # from scratch, no pretrained BN statistics; GroupNorm has no train/eval gap
    decoder_semantics: str = "all_layers"
    action_frame: str = "absolute"
    tactile_ref: str = "none"
    executor: str = "ensemble"  # "ensemble" (temporal ensembling, query every step) | "queue"
    n_action_steps: int = 0  # queue executor: actions run per chunk (0 = the whole chunk)
    ensemble_coeff: float = ENSEMBLE_COEFF
    cameras: list = field(default_factory=list)
    pads: list = field(default_factory=list)
    proprio_dim: int = 14
    action_dim: int = 7

    def to_dict(self) -> dict:
        d = asdict(self)
        d["camera_hw"], d["tactile_hw"], d["corr_hw"] = list(self.camera_hw), list(self.tactile_hw), list(self.corr_hw)
        return d


MODEL_PRESETS = {
    "tiny": dict(hidden=64, ffn=128, heads=2, enc_layers=1, dec_layers=2, vae_enc_layers=1, latent_dim=8,
                 chunk_size=8, dropout=0.0, camera_hw=(32, 32), tactile_hw=(24, 32), corr_hw=(24, 32), resnet_width=8),
    "cpu": dict(hidden=128, ffn=512, heads=4, enc_layers=2, dec_layers=3, vae_enc_layers=2, latent_dim=32,
                chunk_size=25, dropout=0.1, camera_hw=(64, 64), tactile_hw=(48, 64), corr_hw=(36, 48),
                resnet_width=16, corr_resnet_width=8),
    # Table 6 of the paper; images at the simulator's native size; full-width ResNet-18.
    "paper": dict(hidden=512, ffn=3200, heads=8, enc_layers=4, dec_layers=7, vae_enc_layers=4, latent_dim=32,
                  chunk_size=100, beta=10.0, dropout=0.1, camera_hw=(128, 128), tactile_hw=(120, 160),
                  corr_hw=(120, 160), resnet_width=64),
}

DEFAULT_TACTILE = {"act": "none", "act_t": "raw", "tactile_act": "raw", "vitacmotor": "tmc"}
ALLOWED_TACTILE = {"act": TACTILE_REPRS, "act_t": ("raw",), "tactile_act": ("raw",), "vitacmotor": TACTILE_REPRS}


def make_act_config(name: str, preset: str, info: dict, options: dict) -> tuple[ACTConfig, dict]:
    """Build (model config, train overrides) from a policy name, preset, dataset info and user options.

    ``options`` may hold ``fusion``, ``tactile_repr``, any ACTConfig field (e.g. ``chunk_size``) and
    any training-preset key (e.g. ``lr``); anything else is a VitacError naming the allowed keys.
    """
    from vitacbullet.training.presets import PRESETS, TRAIN_PRESETS

    check_choice("policy", name, ACT_FAMILY)
    check_choice("preset", preset, PRESETS)
    options = dict(options or {})
    kw = dict(MODEL_PRESETS[preset])
    tactile = options.pop("tactile_repr", None) or DEFAULT_TACTILE[name]
    fusion = options.pop("fusion", None)
    if name == "vitacmotor":
        fusion = fusion or "mot"
        check_choice("fusion", fusion, FUSIONS)
    elif fusion not in (None, "none"):
        raise VitacError(f"--fusion applies to vitacmotor only (got {fusion!r} for {name}); drop it")
    else:
        fusion = "none"
    if tactile not in ALLOWED_TACTILE[name]:
        raise VitacError(f"--tactile-repr {tactile!r} is not available for {name}; choose one of: "
                         f"{', '.join(ALLOWED_TACTILE[name])}")
    if name == "vitacmotor" and fusion == "cross_attn" and tactile == "none":
        raise VitacError("fusion 'cross_attn' needs tactile tokens to attend to; use --tactile-repr tmc|raw|cumulative")
    model_fields = {f.name for f in fields(ACTConfig)} - {"policy", "preset", "cameras", "pads",
                                                          "proprio_dim", "action_dim"}
    train = {}
    for k, v in options.items():
        if k in model_fields:
            kw[k] = tuple(v) if k.endswith("_hw") else v
        elif k in TRAIN_PRESETS[preset]:
            train[k] = v
        else:
            raise VitacError(f"unknown option {k!r} for {name}; choose from: "
                             f"{', '.join(sorted(model_fields | set(TRAIN_PRESETS[preset])))}")
    shapes = info["shapes"]
    cameras = [c for c in ("third", "wrist") if f"pixels/{c}" in shapes]
    pads = [p for p in ("left", "right") if f"tactile/{p}" in shapes]
    if not cameras:
        raise VitacError("the dataset has no ('pixels', cam) images; the ACT family needs at least one camera")
    cfg = ACTConfig(policy=name, preset=preset, tactile_repr=tactile, fusion=fusion, cameras=cameras, pads=pads,
                    proprio_dim=int(info["proprio_dim"]), action_dim=int(info["action_dim"]), **kw)
    check_choice("decoder_semantics", cfg.decoder_semantics, DECODER_SEMANTICS)
    check_choice("executor", cfg.executor, ("ensemble", "queue"))
    check_choice("action_frame", cfg.action_frame, ACTION_FRAMES)
    check_choice("tactile_ref", cfg.tactile_ref, TACTILE_REFS)
    if cfg.hidden % cfg.heads:
        raise VitacError(f"hidden {cfg.hidden} must be divisible by heads {cfg.heads}")
    return cfg, train

"""Diffusion Policy (Chi et al. 2023), the paper's DP* baseline, and the machinery Policy Consensus reuses.

- ``DiffusionNet``: observation encoders (GroupNorm ResNet-18 + spatial-softmax keypoints, one per
  camera and one per tactile pad; a pad's encoder also reads its input's magnitude features unless
  ``touch_magnitude=False``) and the FiLM-conditioned 1-D U-Net; ``encode(obs) -> cond`` once per
  observation, ``denoise(x_t, t, cond) -> ε`` once per diffusion step.
- ``DiffusionPolicyBase``: everything around a denoiser — normalization buffers, observation history,
  image preprocessing, the diffusion loss, DDIM/DDPM sampling, EMA weights for inference, and the
  per-env action queue. ``DiffusionPolicy`` (``dp``) plugs one ``DiffusionNet`` into it.

Follows the Policy contract (algorithms/common/base.py): ``from_dataset``/``from_config``,
``config`` (with ``obs_horizon`` = n_obs_steps, so training batches carry every observation key as
(B, n_obs, ...), oldest first, repeat-padded at episode starts), ``fit_stats``, ``param_groups``
(AdamW betas 0.95/0.999), ``on_step_end`` (EMA update). EMA weights are buffers (``ema.*``) inside
``model.safetensors``, so checkpoints and ``--resume`` carry them with no extra file.

Prediction window: ``action_offset = 0``, the chunk starts at the current step t and its first
``n_action_steps`` actions are executed. (The reference predicts from t − n_obs + 1 and discards the
past entries; starting at t spends no capacity on actions already taken.)
"""
from __future__ import annotations

import copy

import numpy as np
import torch
import torch.nn.functional as F
from tensordict import TensorDict
from torch import nn

from vitacbullet.algorithms.common.base import Policy, register_policy, subsample
from vitacbullet.algorithms.common.ema import EMA
from vitacbullet.algorithms.common.encoders import ResNet18, SpatialSoftmax, resize, rgb_image
from vitacbullet.algorithms.common.fast import is_plain
from vitacbullet.algorithms.common.executor import ChunkPolicy, predict_rows
from vitacbullet.algorithms.common.magnitude import TouchMagnitude
from vitacbullet.algorithms.common.normalize import Normalizer
from vitacbullet.algorithms.common.schedulers import NoiseSchedule
from vitacbullet.algorithms.diffusion.configuration_diffusion import ADAM_BETAS, DiffusionConfig
from vitacbullet.algorithms.diffusion.unet1d import ConditionalUnet1D
from vitacbullet.data.dataset import key_str
from vitacbullet.errors import VitacError

TACTILE_CHANNELS = {"raw": 3, "cumulative": 2, "tmc": 1}
TACTILE_KINDS = {"raw": "rgb", "cumulative": "flow", "tmc": "tmc"}  # input kinds of algorithms/common/magnitude.py


def tactile_key(repr_: str, pad: str) -> tuple:
    """Dataset/env key holding tactile representation ``repr_`` of ``pad``."""
    return {"raw": ("tactile", pad), "tmc": ("tmc", pad), "cumulative": ("flow", pad, "cumulative")}[repr_]


def key_name(key) -> str:
    return "_".join(key) if isinstance(key, tuple) else key


def input_keys(cfg: DiffusionConfig) -> list:
    """Observation keys a config reads, in a fixed order (cameras, tactile maps, proprio)."""
    keys = [("pixels", cam) for cam in cfg.cameras]
    if cfg.use_tactile:
        keys += [tactile_key(cfg.tactile_repr, pad) for pad in cfg.pads]
    if cfg.use_proprio:
        keys.append("proprio")
    return keys


def check_finite(name, x: torch.Tensor, where: str) -> None:
    if x.is_floating_point() and not torch.isfinite(x).all():
        raise VitacError(f"{name!r} in the {where} contains NaN or inf; regenerate that data (or check the sensor/"
                         "environment that produced it) before training or acting")


class ImageEncoder(nn.Module):
    """GroupNorm ResNet-18 → spatial-softmax keypoints → linear feature (robomimic/DP's VisualCore).

    ``magnitude`` (a touch input kind: rgb | tmc | flow): the input's log-scale magnitude statistics
    (algorithms/common/magnitude.py) are concatenated to the keypoints before the linear feature, since
    the ResNet and the keypoints are both blind to the input's scale.
    """

    def __init__(self, in_channels: int, width: int, num_kp: int, feature_dim: int, norm: str = "group",
                 magnitude: str | None = None):
        super().__init__()
        self.backbone = ResNet18(in_channels, width, norm=norm)
        self.pool = SpatialSoftmax(self.backbone.out_channels, num_kp)
        self.magnitude = TouchMagnitude(in_channels, magnitude) if magnitude else None  # no weights of its own
        n_mag = self.magnitude.out_features if magnitude else 0
        self.out = nn.Linear(self.pool.out_features + n_mag, feature_dim)

    def forward(self, x):
        k = self.pool(self.backbone(x))
        if self.magnitude is not None:
            k = torch.cat([k, self.magnitude(x)], -1)
        # no activation after the projection, as in robomimic's VisualCore: a ReLU here left about half
        # of the features of a cpu-preset checkpoint at zero for every input (dead, so no gradient)
        return self.out(k)


class DiffusionNet(nn.Module):
    """Encoders for the inputs of ``cfg`` and a conditional U-Net denoiser."""

    def __init__(self, cfg: DiffusionConfig):
        super().__init__()
        self.cfg = cfg
        self.keys = input_keys(cfg)
        self.encoders = nn.ModuleDict()
        self.groups: dict[str, list] = {}  # encoder name -> the keys it encodes, as one batch
        per_step = 0
        for key in self.keys:
            if key == "proprio":
                per_step += cfg.proprio_dim
                continue
            name = self.encoder_name(key)
            if name not in self.encoders:
                if key[0] == "pixels":  # cameras keep their scale-invariant encoder (lighting)
                    self.encoders[name] = ImageEncoder(3, cfg.encoder_width, cfg.num_keypoints, cfg.feature_dim)
                else:
                    self.encoders[name] = ImageEncoder(
                        TACTILE_CHANNELS[cfg.tactile_repr], cfg.encoder_width, cfg.num_keypoints, cfg.feature_dim,
                        cfg.touch_norm, TACTILE_KINDS[cfg.tactile_repr] if cfg.touch_magnitude else None)
            self.groups.setdefault(name, []).append(key)
            per_step += cfg.feature_dim
        self.cond_dim = per_step * cfg.n_obs_steps
        self.unet = ConditionalUnet1D(cfg.action_dim, self.cond_dim, cfg.down_dims, cfg.step_embed_dim,
                                      cfg.kernel_size, cfg.n_groups)

    def encoder_name(self, key) -> str:
        """The encoder of an image key: its own, or with ``share_pad_encoder`` one for all tactile pads."""
        if self.cfg.share_pad_encoder and key[0] != "pixels":
            return "tactile_pads"
        return key_name(key)

    def encode(self, obs: dict) -> torch.Tensor:
        """obs: key -> (B, n_obs, ...) preprocessed tensors; returns (B, cond_dim).

        Keys that share an encoder go through it as one batch: on one core a ResNet call at these
        sizes costs about the same for a batch of 4 as of 2.
        """
        feats = {"proprio": obs["proprio"]} if "proprio" in self.keys else {}
        for name, keys in self.groups.items():
            b, n = obs[keys[0]].shape[:2]
            x = torch.cat([obs[k].flatten(0, 1) for k in keys])
            for k, f in zip(keys, self.encoders[name](x).view(len(keys), b, n, -1)):
                feats[k] = f
        return torch.cat([feats[k] for k in self.keys], -1).flatten(1)

    def denoise(self, x_t, t, cond):
        return self.unet(x_t, t, cond)


class DiffusionPolicyBase(ChunkPolicy, Policy):
    """Shared diffusion training/inference around ``self.model`` (``encode``/``denoise``/``keys``)."""

    config_class = DiffusionConfig

    def __init__(self, cfg, train: dict | None = None, obs_shapes: dict | None = None, task: str | None = None):
        super().__init__()
        cfg = self.config_class.from_dict(cfg) if isinstance(cfg, dict) else cfg.validate()
        if cfg.action_dim <= 0 or (cfg.use_proprio and cfg.proprio_dim <= 0):
            raise VitacError(f"{self.name} needs action_dim and proprio_dim (got {cfg.action_dim}, {cfg.proprio_dim}); "
                             "build it with from_dataset(...), which reads them from the dataset")
        self.cfg = cfg
        self.action_norm = Normalizer(cfg.action_dim, "min_max")
        self.proprio_norm = Normalizer(max(cfg.proprio_dim, 1), "min_max")
        # Scalar scales of the float tactile maps (TMC values, flow in pixels), fitted on the training set.
        self.register_buffer("tmc_scale", torch.ones(()))
        self.register_buffer("flow_scale", torch.ones(()))
        self.schedule = NoiseSchedule(cfg.num_train_steps, cfg.beta_schedule, prediction=cfg.prediction,
                                      clip_sample=cfg.clip_sample, clip_range=cfg.clip_range)
        self.model = self.build_model(cfg)
        self.ema = EMA(self.model, cfg.ema_power, cfg.ema_inv_gamma, 0.0, cfg.ema_max_decay,
                       cfg.ema_update_after_step) if cfg.use_ema else None
        self._ema_model_cache = []  # [module] holding the EMA weights; a list so it is not a submodule
        self.register_load_state_dict_post_hook(lambda module, keys: module._ema_model_cache.clear())
        self._hist = None  # per-env observation history (TensorDict (B, n_obs)) and fill count
        self._hist_count = None
        self.seed(cfg.seed)
        self.config = self.config_layout(cfg, train, obs_shapes, task, [key_str(k) for k in self.model.keys],
                                         cfg.horizon, obs_horizon=cfg.n_obs_steps, executor="queue",
                                         n_action_steps=cfg.n_action_steps)

    def build_model(self, cfg) -> nn.Module:
        """The denoiser: ``encode(obs) -> cond``, ``denoise(x_t, t, cond) -> ε`` and its input ``keys``."""
        raise NotImplementedError

    @property
    def input_keys(self) -> list:
        return list(self.model.keys)

    @torch.no_grad()
    def fit_stats(self, td: TensorDict, max_frames: int = 4096) -> dict:
        """Min–max action/proprio statistics over the training frames; RMS scale of float tactile maps."""
        keys = ("action", "proprio") if self.cfg.use_proprio else ("action",)
        for key in keys:
            self._require(td, key, "dataset")
            x = td[key].float()
            check_finite(key, x, "dataset")
            (self.action_norm if key == "action" else self.proprio_norm).fit(x)
        # A proprio dim constant in training would be amplified x1/eps at test time: pass it unscaled.
        pn = self.proprio_norm
        pn.scale[pn.scale <= pn.eps] = 1.0
        n = td.batch_size[0]
        sub = subsample(n, max_frames)
        for kind, buf in (("tmc", self.tmc_scale), ("flow", self.flow_scale)):
            keys = [k for k in self.input_keys if isinstance(k, tuple) and k[0] == kind]
            if keys:
                for k in keys:
                    self._require(td, k, "dataset")
                x = torch.cat([td.get(k)[sub].float().flatten() for k in keys])
                check_finite(kind, x, "dataset")
                buf.fill_(float(x.pow(2).mean().sqrt().clamp_min(1e-6)))
        self._ema_model_cache.clear()
        summary = {"action": {"min": (self.action_norm.shift - self.action_norm.scale).tolist(),
                              "max": (self.action_norm.shift + self.action_norm.scale).tolist()},
                   "proprio": {"min": (self.proprio_norm.shift - self.proprio_norm.scale).tolist(),
                               "max": (self.proprio_norm.shift + self.proprio_norm.scale).tolist()},
                   "tmc_scale": float(self.tmc_scale), "flow_scale": float(self.flow_scale), "frames": n}
        self.config["normalization"] = summary
        return summary

    # ---- hooks for the training loop -------------------------------------------------------
    def param_groups(self) -> list:
        """One AdamW group with the reference's betas (the EMA copy is buffers, never optimized)."""
        return [{"params": [p for p in self.parameters() if p.requires_grad], "betas": ADAM_BETAS}]

    def on_step_end(self, step: int | None = None) -> None:
        """Called after every optimizer step: updates the EMA weights."""
        if self.ema is not None:
            self.ema.update(self.model)
            self._ema_model_cache.clear()

    def seed(self, seed: int) -> None:
        """Seed the generator of inference noise (same seed, same actions)."""
        self._act_seed = int(seed)
        self._act_gen = None
        self._row_gens = {}  # env row -> generator of its current episode (see reset(seeds=...))

    def _generator(self, device) -> torch.Generator:
        if self._act_gen is None or self._act_gen.device != torch.device(device):
            self._act_gen = torch.Generator(device=device).manual_seed(self._act_seed)
        return self._act_gen

    # ---- observations ----------------------------------------------------------------------
    @staticmethod
    def _require(td, key, where):
        if key not in td.keys(include_nested=True):
            hint = ""
            if isinstance(key, tuple) and key[0] == "flow":
                hint = " (tactile_repr=cumulative needs flows: write the dataset with `vitacbullet demos --flows`)"
            raise VitacError(f"{key!r} is missing from the {where}{hint}; pick a tactile_repr/cameras the data has "
                             f"(available: {', '.join(sorted(key_str(k) for k in td.keys(True, True)))})")

    def _preprocess(self, key, x: torch.Tensor, train: bool) -> torch.Tensor:
        """(B, n, *raw) -> (B, n, ...) float input of the encoders (images: C×H×W)."""
        cfg = self.cfg
        if key == "proprio":
            return self.proprio_norm(x.float())
        b, n = x.shape[:2]
        kind = key[0]
        hw = (cfg.image_size, cfg.image_size) if kind == "pixels" else tuple(cfg.tactile_size)
        if kind in ("pixels", "tactile"):
            if x.shape[-1] != 3:
                raise VitacError(f"{key!r} must be (..., H, W, 3) RGB, got shape {tuple(x.shape)}")
            if is_plain():  # the path rgb_image replaces: float conversion, then resize
                img = x.flatten(0, 1).permute(0, 3, 1, 2).float()
                img = resize(img / 255.0 if x.dtype == torch.uint8 else img, hw)
            else:
                img = rgb_image(x.flatten(0, 1), hw)
        elif kind == "tmc":
            img = x.flatten(0, 1).float()
            img = resize((img if img.dim() == 4 else img.unsqueeze(1)) / self.tmc_scale, hw)
        else:  # flow: (..., h, w, 2)
            img = resize(x.flatten(0, 1).permute(0, 3, 1, 2).float() / self.flow_scale, hw)
        if kind == "pixels" and cfg.crop_size:
            img = self._crop(img, cfg.crop_size, train)
        return img.reshape(b, n, *img.shape[1:])

    @staticmethod
    def _crop(img, size, train):
        """Random crop per image when training (global torch RNG), center crop otherwise (the reference)."""
        n, _, h, w = img.shape
        if not train:
            top, left = (h - size) // 2, (w - size) // 2
            return img[:, :, top:top + size, left:left + size]
        top = torch.randint(0, h - size + 1, (n,)).to(img.device)
        left = torch.randint(0, w - size + 1, (n,)).to(img.device)
        ar = torch.arange(size, device=img.device)
        rows, cols = (top[:, None] + ar)[:, :, None], (left[:, None] + ar)[:, None, :]
        return img[torch.arange(n, device=img.device)[:, None, None], :, rows, cols].permute(0, 3, 1, 2)

    def batch_history(self, batch: TensorDict) -> TensorDict:
        """The (B, n_obs) observation history of a training batch (keys arrive as (B, n_obs, ...))."""
        n_obs, b = self.cfg.n_obs_steps, batch.batch_size[0]
        out = TensorDict({}, [b, n_obs], device=batch.device)
        for key in self.input_keys:
            self._require(batch, key, "batch")
            x = batch.get(key)
            frame = self.config["obs_shapes"].get(key_str(key))
            want = (b, n_obs, *frame) if frame is not None else None
            if n_obs == 1 and (frame is None or tuple(x.shape) == (b, *frame)):
                x = x.unsqueeze(1)
            if (want is not None and tuple(x.shape) != want) or x.dim() < 3 or x.shape[1] != n_obs:
                raise VitacError(f"batch entry {key_str(key)!r} has shape {tuple(x.shape)}, expected (B, n_obs="
                                 f"{n_obs}, ...): build batches with the training loop's sampler, which stacks "
                                 "the observation history (config['obs_horizon'])")
            out.set(key, x)
        return out

    def _encoder_inputs(self, hist: TensorDict, where: str, train: bool) -> dict:
        out = {}
        for key in self.input_keys:
            self._require(hist, key, where)
            x = hist.get(key)
            check_finite(key_str(key), x, where)
            out[key] = self._preprocess(key, x, train)
        return out

    # ---- training --------------------------------------------------------------------------
    def loss(self, batch: TensorDict) -> TensorDict:
        """ε-prediction (or x0) MSE at a uniformly drawn diffusion step; noise from the global torch RNG."""
        cfg = self.cfg
        self._require(batch, "action_chunk", "batch")
        chunk = batch["action_chunk"]
        if chunk.dim() != 3 or chunk.shape[1] < cfg.horizon or chunk.shape[2] != cfg.action_dim:
            raise VitacError(f"action_chunk must be (B, K>={cfg.horizon}, {cfg.action_dim}), got {tuple(chunk.shape)}; "
                             f"precompute chunks of config['chunk_size']={cfg.horizon}")
        check_finite("action_chunk", chunk, "batch")
        actions = chunk[:, :cfg.horizon].float()
        b = actions.shape[0]
        if "action_is_pad" in batch.keys():
            is_pad = batch["action_is_pad"][:, :cfg.horizon].bool()
            # Steps past the last valid one repeat it, and steps before the first repeat that (the
            # reference's edge padding); masked steps between valid ones (labels a demo marks as not to
            # imitate) keep their recorded values, a trajectory to denoise, just not a target.
            pos = torch.arange(actions.shape[1], device=actions.device).expand(b, -1)
            last = torch.where(is_pad, -1, pos).amax(1).clamp_min(0)
            first = torch.where(is_pad, actions.shape[1], pos).amin(1).clamp_max(actions.shape[1] - 1)
            rows = torch.arange(b, device=actions.device)
            after, before = pos > last[:, None], pos < first[:, None]
            actions = torch.where(after[..., None], actions[rows, last][:, None], actions)
            actions = torch.where(before[..., None], actions[rows, first][:, None], actions)
            edge = after | before
        else:
            is_pad = edge = torch.zeros(actions.shape[:2], dtype=torch.bool, device=actions.device)
        x0 = self.action_norm(actions)
        cond = self.model.encode(self._encoder_inputs(self.batch_history(batch), "batch", train=self.training))
        # Drawn from the CPU generator (then moved): train_state.pt saves that one, so --resume is bit-exact
        # on a GPU too.
        noise = torch.randn(x0.shape).to(x0.device)
        t = self.schedule.sample_timesteps(b).to(x0.device)
        pred = self.model.denoise(self.schedule.add_noise(x0, noise, t), t, cond)
        err = F.mse_loss(pred, self.schedule.training_target(x0, noise), reduction="none")
        # mask_padding leaves every padded step out of the loss; without it (the reference) the edge
        # padding is a target, but a masked step between valid ones never is
        valid = (~is_pad if cfg.mask_padding else ~(is_pad & ~edge))[..., None].float()
        if cfg.mask_padding or not bool(valid.all()):
            loss = (err * valid).sum() / (valid.sum() * err.shape[-1]).clamp_min(1)
        else:
            loss = err.mean()
        return TensorDict({"loss_diffusion": loss}, [])

    # ---- inference -------------------------------------------------------------------------
    def inference_model(self) -> nn.Module:
        """The EMA-weighted model (evaluation uses it), or the raw one before any EMA update."""
        if self.ema is None or int(self.ema.step) == 0:
            return self.model
        dev = self.ema.step.device
        if not self._ema_model_cache or next(self._ema_model_cache[0].parameters()).device != dev:
            m = copy.deepcopy(self.model).eval().requires_grad_(False)
            self.ema.copy_to(m)
            self._ema_model_cache[:] = [m]
        return self._ema_model_cache[0]

    @torch.no_grad()
    def sample(self, hist: TensorDict, generator: torch.Generator | None = None) -> torch.Tensor:
        """Action chunks (B, horizon, A) in dataset units for observation histories (B, n_obs)."""
        cfg = self.cfg
        model = self.inference_model()
        dev = self.action_norm.shift.device
        cond = model.encode(self._encoder_inputs(hist.to(dev), "observation", train=False))
        gen = generator if generator is not None else self._generator(dev)
        x = torch.randn((hist.batch_size[0], cfg.horizon, cfg.action_dim), generator=gen, device=dev)
        x = self.schedule.sample(lambda x_t, t: model.denoise(x_t, t, cond), x, cfg.sampler,
                                 cfg.num_inference_steps, cfg.ddim_eta, gen)
        return self.action_norm.inverse(x)

    @torch.no_grad()
    def predict_chunk(self, obs: TensorDict) -> torch.Tensor:
        """(B, horizon, A) on the CPU from histories (B, n_obs), or single frames (B,) (repeated n_obs times)."""
        keys = self.input_keys
        obs = obs.select(*keys)
        if obs.batch_dims == 1:
            obs = obs.unsqueeze(1).expand(obs.batch_size[0], self.cfg.n_obs_steps)
        return self.sample(obs).cpu()

    def _predict_rows(self, hist: TensorDict, rows) -> torch.Tensor:
        """Chunks for ``rows``; rows with their own generator are sampled one by one (batch-invariant)."""
        if not self._row_gens:
            return self.predict_chunk(hist[rows.to(hist.device)])
        return predict_rows(lambda r: self.sample(hist[r:r + 1], self._row_gens.get(r)).cpu(), rows)

    def reset(self, env_ids=None, seeds=None) -> None:
        """Forget queued actions and the observation history of all envs, or of ``env_ids`` (indices or mask).

        ``seeds`` (one per reset row, e.g. the episodes' seeds): each row then draws its inference noise
        from its own generator, so an episode's actions do not depend on which other episodes share
        the batch (worker count, resume). Without seeds, all rows share the policy's generator.
        """
        if env_ids is not None:
            env_ids = torch.as_tensor(env_ids)
            env_ids = torch.nonzero(env_ids).flatten() if env_ids.dtype == torch.bool else env_ids.long().flatten()
        super().reset(env_ids)
        if env_ids is None:
            self._row_gens = {}
        rows = env_ids.tolist() if env_ids is not None else list(range(len(seeds) if seeds is not None else 0))
        for i, r in enumerate(rows):
            if seeds is None:
                self._row_gens.pop(int(r), None)
            else:
                state = np.random.SeedSequence([self._act_seed, int(seeds[i])]).generate_state(1)[0]
                self._row_gens[int(r)] = torch.Generator(device=self.action_norm.shift.device).manual_seed(int(state))
        if env_ids is None or self._hist is None:
            self._hist = self._hist_count = None
        else:
            self._hist_count[env_ids.to(self._hist_count.device)] = 0

    def _push_history(self, obs: TensorDict) -> TensorDict:
        """Append this step's frames (B,) to the per-env history; fresh rows repeat the current frame."""
        n, n_obs = obs.batch_size[0], self.cfg.n_obs_steps
        if self._hist is None or self._hist.batch_size[0] != n:
            self._hist = obs.unsqueeze(1).expand(n, n_obs).clone()
            self._hist_count = torch.zeros(n, dtype=torch.long, device=obs.device)
            super().reset()  # a new batch of envs: the executor starts over too
        hist = self._hist
        hist[:, :-1] = hist[:, 1:].clone()
        hist[:, -1] = obs
        fresh = self._hist_count == 0
        if bool(fresh.any()):
            hist[fresh] = obs[fresh].unsqueeze(1).expand(int(fresh.sum()), n_obs)
        self._hist_count += 1
        return hist

    @torch.no_grad()
    def act(self, td: TensorDict) -> TensorDict:
        """Set ``td["action"]`` (B, A) (or (A,)); replans a row when its queue of n_action_steps runs out."""
        keys = self.input_keys
        missing = [key_str(k) for k in keys if k not in td.keys(include_nested=True)]
        if missing:
            raise VitacError(f"act() got no {missing} (needed by this {self.name}); pass the env's observation td")
        unbatched = td.batch_dims == 0
        obs = td.select(*keys)
        obs = obs.unsqueeze(0) if unbatched else obs
        for k in keys:
            check_finite(key_str(k), obs.get(k), "observation")
        obs = obs.to(self.action_norm.shift.device)
        if self.executor is None:
            self.set_executor()
        hist = self._push_history(obs)
        was_training = self.training
        self.eval()
        try:
            action = self.executor(obs.batch_size[0], lambda rows: self._predict_rows(hist, rows))
        finally:
            self.train(was_training)
        action = action.to(td.device or "cpu")  # the env runs on the CPU
        td.set("action", action[0] if unbatched else action)
        return td


@register_policy("dp")
class DiffusionPolicy(DiffusionPolicyBase):
    """``dp``: one conditional U-Net denoiser over cameras (+ optional tactile) and proprio."""

    def build_model(self, cfg):
        return DiffusionNet(cfg)
